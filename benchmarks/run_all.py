"""Run every benchmark of this folder with --write: benchmarks/results.md and a combined results.json.

    python benchmarks/run_all.py                     # the full set (tens of minutes on a 2-core CPU)
    python benchmarks/run_all.py --quick             # few repeats, small sizes: a smoke run, written to a
                                                     # temporary folder (or --results-dir) unless --in-place
    python benchmarks/run_all.py --only imagination sampling
    python benchmarks/run_all.py --device cuda       # on a GPU: the training step and imagination, their own
                                                     # sections ("... on CUDA") and results_cuda.json

Each benchmark runs in its own process (its own thread settings, no memory carried over) and writes its
section of results.md and its results_<name>.json; this script then puts the machine header and the
command at the top of results.md and gathers every JSON into results.json. Run it on a quiet machine:
other jobs on the same cores change every number.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from machine import machine_header, machine_info  # noqa: E402

#: name -> (script, full-run arguments, --quick arguments, its JSON file)
BENCHMARKS = {
    "training_step": ("bench_training_step.py", ["--sizes", "64", "128"],
                      ["--models", "cpu", "--sizes", "64", "--phases", "generator", "--repeats", "1", "--threads", "1"],
                      "results_training_step.json"),
    "grouped_encoders": ("bench_grouped_encoders.py", [], ["--phases", "generator", "--repeats", "1"],
                         "results_grouped_encoders.json"),
    "imagination": ("bench_imagination.py", ["--compile"], ["--quick"], "results_imagination.json"),
    "sampling": ("bench_sampling.py", [], ["--quick"], "results_sampling.json"),
    "world_model_step": ("bench_world_model_step.py", [], ["--repeats", "2", "--horizon", "5"],
                         "results_world_model_step.json"),
    "render": ("bench_render.py", [], ["--quick"], "results_render.json"),
    "planning": ("bench_planning.py", [], ["--decisions", "4", "--warmup", "2"], "results_planning.json"),
    # needs the git history (the commit the performance issue was filed on)
    "since_filing": ("bench_since_filing.py", ["--rounds", "3"], ["--rounds", "1", "--repeats", "1", "--threads", "1"],
                     "results_since_filing.json"),
    # needs the official code's TF venv (../shared/official-baseline/README.md); fails with that message if absent
    "official": ("bench_official.py", ["--rounds", "3"], ["--phases", "generator", "--steps", "1", "--threads", "1"],
                 "results_official.json"),
}
#: the benchmarks that run on a GPU with --device cuda, and the JSON each writes there
CUDA_JSON = {"training_step": "results_training_step_cuda.json", "imagination": "results_imagination_cuda.json"}
TOP = "# Benchmark results"


def write_top(results: Path, header: str, quick: bool) -> None:
    """The machine header and the one command, between the title and the first section of results.md."""
    body = results.read_text() if results.exists() else TOP + "\n"
    rest = body[body.find("\n## "):] if "\n## " in body else ""
    top = (f"{TOP}\n\nEvery section is written by its benchmark; all of them at once: `python benchmarks/run_all.py` "
           f"(results.json gathers the numbers). Last `run_all`{' --quick (few repeats: not for comparison)' if quick else ''}: "
           f"{header}.\n")
    results.write_text(top + rest)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="few repeats and small sizes: checks that everything runs")
    p.add_argument("--only", nargs="+", choices=list(BENCHMARKS), default=list(BENCHMARKS))
    p.add_argument("--results-dir", type=Path, default=None,
                   help="where results.md and the JSON files go (default: benchmarks/, or a temporary folder with --quick)")
    p.add_argument("--in-place", action="store_true", help="with --quick: write into benchmarks/ anyway")
    p.add_argument("--device", default="cpu", help="cuda: only the benchmarks that run on a GPU, on it")
    args = p.parse_args(argv)
    cuda = args.device.startswith("cuda")
    if cuda:
        from machine import check_device
        check_device(args.device)
        args.only = [name for name in args.only if name in CUDA_JSON]
    if args.results_dir is None:
        args.results_dir = Path(tempfile.mkdtemp(prefix="acvg_bench_")) if args.quick and not args.in_place else HERE
    args.results_dir.mkdir(parents=True, exist_ok=True)
    results = args.results_dir / "results.md"
    if args.results_dir != HERE and not results.exists() and (HERE / "results.md").exists():
        results.write_text((HERE / "results.md").read_text())  # start from the current page
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(HERE.parent), os.environ.get("PYTHONPATH")])))
    machine = machine_info()
    machine.pop("threads")  # each benchmark states its own
    combined = {"machine": machine, "quick": args.quick, "benchmarks": {}}
    failed = []
    for name in args.only:
        script, full, quick, json_name = BENCHMARKS[name]
        command = [sys.executable, str(HERE / script), *(quick if args.quick else full), "--write",
                   "--results-dir", str(args.results_dir)]
        if cuda:
            command += ["--device", args.device]
            json_name = CUDA_JSON[name]
        print(f"== {name}: {' '.join(command[1:])}", flush=True)
        tic = time.perf_counter()
        done = subprocess.run(command, env=env, cwd=HERE.parent, check=False)
        seconds = time.perf_counter() - tic
        print(f"== {name}: exit {done.returncode} after {seconds:.0f} s", flush=True)
        entry = {"command": " ".join(["python", f"benchmarks/{script}", *command[2:]]), "seconds": seconds,
                 "returncode": done.returncode}
        path = args.results_dir / json_name
        if done.returncode == 0 and path.exists():
            entry["results"] = json.loads(path.read_text())
        else:
            failed.append(name)
        combined["benchmarks"][name] = entry
    header = machine_header(None)
    header = re.sub(r", \d+ thread\(s\)", "", header)  # each benchmark states its own threads
    if not cuda:  # the page's top line is the CPU run's; a GPU run's header is in its own sections
        write_top(results, header, args.quick)
    combined_path = args.results_dir / ("results_cuda.json" if cuda else "results.json")
    combined_path.write_text(json.dumps(combined, indent=1))
    print(f"wrote {results} and {combined_path}" + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
