"""What every benchmark header states: CPU model, flags of note, cores, torch version, date."""

from __future__ import annotations

import os
import platform
from datetime import date
from pathlib import Path

import torch

#: /proc/cpuinfo flags that decide which kernels run: bf16 / AMX matrix units, AVX-512, AVX2, FMA.
FLAGS_OF_NOTE = ("avx512_bf16", "amx_bf16", "amx_tile", "amx_int8", "avx512f", "avx512_vnni", "avx2", "fma")


def cpu_info() -> dict:
    """{"model", "flags" (those of FLAGS_OF_NOTE it has), "logical_cpus"} from /proc/cpuinfo where it exists."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
    except OSError:
        pass
    return {"model": model, "flags": [f for f in FLAGS_OF_NOTE if f in flags], "logical_cpus": os.cpu_count()}


def machine_info(threads: int | None = None) -> dict:
    info = cpu_info()
    info.update(torch=torch.__version__, python=platform.python_version(), date=date.today().isoformat(),
                threads=torch.get_num_threads() if threads is None else threads)
    return info


def machine_header(threads: int | None = None) -> str:
    """One line: '<CPU>, flags ..., N logical CPUs, T thread(s), torch X, YYYY-MM-DD'."""
    i = machine_info(threads)
    return (f"{i['model']} ({', '.join(i['flags']) or 'no flags of note'}), {i['logical_cpus']} logical CPUs, "
            f"{i['threads']} thread(s), torch {i['torch']}, {i['date']}")
