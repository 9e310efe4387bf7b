"""The replay-buffer storage of a built dataset split: memory-mapped rows gathered with `index_select`."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import TensorStorage


class MemmapRowStorage(TensorStorage):
    """A full, read-only `TensorStorage` over a flat TensorDict of memory-mapped [N, ...] fields.

    `get` with an index tensor (what the samplers pass) gathers every field with `torch.index_select`
    into fresh tensors: on memory-mapped fields that is ~20x cheaper than TensorDict indexing, which goes
    through the memmap subclass per field. Other indices (slices, ints) take TensorStorage's path.
    """

    def __init__(self, rows: TensorDict) -> None:
        super().__init__(rows, max_size=rows.shape[0])
        # plain-tensor views of the same memory: index_select on them skips MemoryMappedTensor's dispatch
        self._fields = {key: value.as_subclass(torch.Tensor) for key, value in rows.items()}

    def get(self, index: Any) -> Any:
        if isinstance(index, tuple) and len(index) == 1:
            index = index[0]
        if isinstance(index, (torch.Tensor, np.ndarray)) and index.ndim == 1 and index.dtype != torch.bool \
                and index.dtype != np.bool_:
            index = torch.as_tensor(index, dtype=torch.long)
            return TensorDict({key: field.index_select(0, index) for key, field in self._fields.items()},
                              batch_size=[index.numel()])
        return super().get(index)
