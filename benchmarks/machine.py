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


def proc_status_kib(*fields: str) -> dict[str, int]:
    """Memory fields of /proc/self/status (VmRSS, VmHWM, RssAnon, ...) in KiB (Linux; {} elsewhere)."""
    out = {}
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            key, _, value = line.partition(":")
            if key in fields:
                out[key] = int(value.split()[0])
    except OSError:
        pass
    return out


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


def check_device(device: str) -> torch.device:
    """`device` as a torch.device, or SystemExit with what is missing (a CUDA run on a machine without one)."""
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit(f"error: --device {device}: torch {torch.__version__} sees no CUDA device here "
                         f"(torch.version.cuda = {torch.version.cuda}); run it on a GPU machine")
    if dev.type not in ("cpu", "cuda"):
        raise SystemExit(f"error: --device {device}: expected cpu or cuda")
    return dev


def device_header(device: torch.device, threads: int | None = None) -> str:
    """machine_header for the CPU; for a GPU its name, memory and CUDA version, then the host's header."""
    if device.type != "cuda":
        return machine_header(threads)
    props = torch.cuda.get_device_properties(device)
    return (f"{props.name} ({props.total_memory / 2**30:.0f} GiB, CUDA {torch.version.cuda}, bf16: "
            f"{torch.cuda.is_bf16_supported()}), host: {machine_header(threads)}")


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work, so that a wall-clock time covers it (a no-op on the CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
