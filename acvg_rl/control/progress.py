"""A control run's finished episodes, kept as it goes in OUT/progress.jsonl, so that a run stopped part-way
resumes: the same command again runs only the episodes not yet there. Every episode is seeded (the env's
reset seed, and the planners' candidates drawn after `torch.manual_seed(seed)`), so a resumed run's episodes are
those of an uninterrupted one; a larger `episodes` adds episodes to a finished run.

The file's first line is the run's key: the config without the keys that do not change an episode's outcome
(`episodes`, `progress`, `record`, `overwrite`, `out`) and the SHA-256 of every run's model file. A file of
another key is not read: the run starts over and rewrites it."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from acvg_rl.control.episodes import EpisodeResult
from acvg_rl.reporting.output_folder import MANIFEST, OutputFolder

PROGRESS_FILE = "progress.jsonl"
#: config keys that change no episode's outcome: a run differing only in them resumes
NOT_IN_KEY = ("episodes", "progress", "record", "overwrite", "out")


def progress_key(config: dict[str, Any], model_files: list[Path]) -> dict[str, Any]:
    """What a resumed run must share with the run that wrote the file."""
    return {"config": {k: v for k, v in config.items() if k not in NOT_IN_KEY},
            "models": [_sha256(Path(p)) for p in model_files]}


class EpisodeProgress:
    """The finished episodes of the run keyed `key` in `out` (read when `tool` wrote the file under that key),
    and `add`, which commits each new one through an `OutputFolder` (never over a file the tool did not write)."""

    def __init__(self, out: str | Path, tool: str, key: dict[str, Any], *, overwrite: bool = False,
                 outputs: tuple[str, ...] = ()) -> None:
        self.out, self.tool, self.key = Path(out), tool, key
        self.overwrite, self.outputs = overwrite, outputs
        self.done: dict[tuple[str, int], EpisodeResult] = self._read()
        self.resumed = len(self.done)

    def get(self, label: str, seed: int) -> EpisodeResult | None:
        return self.done.get((label, int(seed)))

    def add(self, label: str, result: EpisodeResult) -> None:
        """Record `result` and commit the file (the whole of it: atomic, as every commit)."""
        self.done[(label, result.seed)] = result
        folder = OutputFolder.claim(self.out, self.tool, overwrite=self.overwrite, outputs=self.outputs)
        lines = [json.dumps({"key": self.key}, sort_keys=True)]
        lines += [json.dumps({"controller": lab, **_as_dict(r)}) for (lab, _), r in self.done.items()]
        (folder.staging / PROGRESS_FILE).write_text("\n".join(lines) + "\n")
        folder.commit()

    def _read(self) -> dict[tuple[str, int], EpisodeResult]:
        path = self.out / PROGRESS_FILE
        manifest = self.out / MANIFEST
        if not path.is_file() or not manifest.is_file():
            return {}
        try:
            if json.loads(manifest.read_text())["files"].get(PROGRESS_FILE) != self.tool:
                return {}
            lines = path.read_text().splitlines()
            if not lines or json.loads(lines[0]).get("key") != json.loads(json.dumps(self.key, sort_keys=True)):
                return {}  # another configuration's episodes: not these
            done = {}
            for line in lines[1:]:
                row = json.loads(line)
                label = row.pop("controller")
                result = EpisodeResult(**row)
                done[(label, result.seed)] = result
            return done
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: cannot be read to resume ({type(e).__name__}: {e}); remove it to start "
                             f"over, or pass another out=") from None


def _as_dict(result: EpisodeResult) -> dict[str, Any]:
    return {"seed": result.seed, "success": result.success, "collided": result.collided,
            "truncated": result.truncated, "steps": result.steps, "episode_return": result.episode_return,
            "latencies": result.latencies}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
