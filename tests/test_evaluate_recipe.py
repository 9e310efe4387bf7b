"""recipes/evaluate.py on debug runs of the train recipe: the evaluation folder, the action effect, both
ablations, the "not computed" notes for missing weights, and agreement with the train recipe's own evaluation."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from synthetic import build_panning_dataset

ROOT = Path(__file__).resolve().parents[1]
TRAIN, EVALUATE = ROOT / "recipes" / "train_acvg.py", ROOT / "recipes" / "evaluate.py"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs")
    dataset = build_panning_dataset(tmp / "panning")
    env = _env(tmp)
    for model in ("acvg", "mcnet"):
        proc = subprocess.run([sys.executable, str(TRAIN), "preset=debug", "data=built", f"data.path={dataset}",
                               "data.image_size=32", f"run_dir={tmp / model}", f"model={model}", "num_threads=1",
                               "record.enabled=false", "eval.noise.seeds=[0]", f"eval.weights_dir={tmp / 'empty'}"],
                              cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp, dataset


def _env(tmp):
    return {**os.environ, "ACVG_DATA_DIR": str(tmp / "datasets"), "OMP_NUM_THREADS": "1"}


def _evaluate(tmp, *args):
    return subprocess.run([sys.executable, str(EVALUATE), "num_threads=1", *args], cwd=ROOT, env=_env(tmp),
                          capture_output=True, text=True, timeout=600)


def test_evaluate_recipe_writes_the_evaluation_folder(runs):
    tmp, dataset = runs
    out, weights = tmp / "evaluation", tmp / "no_weights"
    proc = _evaluate(tmp, f"runs=[{tmp / 'acvg'},{tmp / 'mcnet' / 'model.pt'}]", "context=3", "horizon=6",
                     "eval.max_windows=4", "eval.batch_size=4", "eval.interval.horizon=4", "eval.noise.seeds=[0,1]",
                     f"eval.weights_dir={weights}", f"out={out}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("eval.json", "per_frame.csv", "results.md", "metrics_per_frame.png", "psnr.png", "ssim.png",
                 "action_error.png", "action_effect.png", "ablation_interval.png", "ablation_noise.png",
                 "example.png", "run.rrd"):
        assert (out / name).exists(), name
    report = json.loads((out / "eval.json").read_text())
    assert report["dataset"] == str(dataset)  # found from the first run's config.yaml
    assert list(report["results"]) == ["acvg", "mcnet", "copy_last", "linear"]
    assert "share" in report["action_effect"]["acvg"]["metrics"]["psnr"] and "mcnet" not in report["action_effect"]
    assert report["ablations"]["interval"]["stride"] == 2 and report["ablations"]["noise"]["seeds"] == [0, 1]
    markdown = (out / "results.md").read_text()
    for name, file in (("lpips", "alexnet-owt-7be5be79.pth"), ("vgg_cosine", "vgg16-397923af.pth"),
                       ("fvd", "i3d_torchscript.pt")):
        note = f"not computed: put {file} in {weights}"
        assert not report["metrics"][name]["computed"] and report["metrics"][name]["note"].startswith(note)
        assert note in markdown and note in proc.stdout
        assert name not in report["results"]["acvg"]  # never a number from a network that is not there
    assert "How much the actions help" in markdown
    psnr_effect = report["action_effect"]["acvg"]["metrics"]["psnr"]
    expected = "its actor wins" if psnr_effect["gap_ci95"][0] > 0 else "the actor's share of it is undefined"
    assert expected in proc.stdout
    assert "Ablation: test interval x2" in markdown and "Ablation: N(0, 0.2)" in markdown

    # the same code as the train recipe's end-of-run evaluation: the same numbers on the same windows (to float32
    # rounding: the trained model ran channels_last, the reloaded one runs the plain layout)
    trained = json.loads((tmp / "acvg" / "eval.json").read_text())
    assert report["results"]["acvg"]["psnr_per_step"] == pytest.approx(trained["results"]["acvg"]["psnr_per_step"],
                                                                       rel=1e-5, abs=1e-5)
    assert report["action_effect"]["acvg"]["metrics"]["psnr"]["gap"] == pytest.approx(
        trained["action_effect"]["acvg"]["metrics"]["psnr"]["gap"], rel=1e-4, abs=1e-5)


def test_evaluate_recipe_errors_are_one_line(runs, tmp_path):
    tmp, _ = runs
    proc = _evaluate(tmp, f"runs=[{tmp_path / 'nope'}]", f"dataset={runs[1]}", f"out={tmp_path / 'out'}")
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "no model.pt" in proc.stderr
    proc = _evaluate(tmp, f"out={tmp_path / 'out'}")
    assert proc.returncode != 0 and "no run to evaluate" in proc.stderr
