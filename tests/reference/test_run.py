"""reference/diffusion.py end to end: evaluation batching, metrics, determinism, bad input."""

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from reference import diffusion as d
from reference import plumbing
from tests import ROOT
from tests.reference.test_record import clouds, polylines

SMOKE = ["--denoising_steps", "10", "--model_dim", "32", "--epochs", "2", "--num_demos", "3",
         "--eval_episodes", "3", "--batch_size", "64"]
PICTURES = ("losses.json", "losses.svg", "ring.svg")


def assert_no_progress_bar(res) -> None:
    """Captured output is not a terminal: the run must not draw bars into it."""
    for name, text in (("stdout", res.stdout), ("stderr", res.stderr)):
        assert "\r" not in text and "%|" not in text and "it/s" not in text, f"{name}: {text}"


def assert_pictures(out: Path, res, curves: dict[str, int]) -> None:
    """losses.json holds each history, losses.svg draws each as one curve of all its values,
    ring.svg shows all N_TOY points of each cloud, and the run's last line names the SVGs."""
    history = json.loads((out / "losses.json").read_text())
    assert {k: len(v["values"]) for k, v in history.items()} == curves
    assert [len(line) for line in polylines((out / "losses.svg").read_text(), "raw")] == \
        list(curves.values())
    assert clouds((out / "ring.svg").read_text()) == dict.fromkeys(
        ("target", "diffusion", "regression"), d.N_TOY)
    last = res.stdout.strip().splitlines()[-1]
    assert str(out / "losses.svg") in last and str(out / "ring.svg") in last, last


def run(args, tmp, check=True, **kw):
    res = subprocess.run([sys.executable, "reference/diffusion.py", *args], cwd=ROOT, text=True,
                         capture_output=True, timeout=300, **kw)
    if check:
        assert res.returncode == 0, res.stderr[-2000:]
    return res


@pytest.fixture(scope="module")
def smoke_demos(tmp_path_factory):
    """A tiny policy setup shared by the evaluation tests (no PushT training needed)."""
    out = tmp_path_factory.mktemp("smoke")
    args = d.parse_args([*SMOKE, "--out", str(out)])
    return args, d.load_demonstrations(args, out)


def test_evaluation_is_batch_independent(smoke_demos):
    """An episode's outcome must not depend on which other episodes share its batch."""
    args, demos = smoke_demos
    torch.set_num_threads(1)
    sched = d.make_schedule(args.denoising_steps)
    policy = d.make_policy(args, demos, init_seed=7)
    poses_alone, poses_batch = [], []
    alone = d.evaluate(policy, sched, demos, args, episodes=[5],
                       on_step=lambda e, s, env: poses_alone.append(env.poses()))
    batch = d.evaluate(policy, sched, demos, args, episodes=range(20),
                       on_step=lambda e, s, env: e == 5 and poses_batch.append(env.poses()))
    assert len(poses_alone) > 10
    assert poses_alone == poses_batch, "episode 5 alone and inside a batch of 20 must agree"
    assert alone["episode_success"] == [batch["episode_success"][5]]


def test_trained_and_untrained_see_the_same_noise(smoke_demos):
    """The per-episode sampler noise is a function of the episode seed only."""
    args, demos = smoke_demos
    sched = d.make_schedule(args.denoising_steps)
    seen = {}

    class Spy(torch.nn.Module):  # a 'policy' that records the x_T it is given
        def forward(self, x, t, obs):
            if t == sched.steps - 1:  # the sampler passes the step as one int
                seen.setdefault(self.name, []).append(x[:3].clone())
            return torch.zeros_like(x)

    for name in ("a", "b"):
        spy = Spy()
        spy.name = name
        d.evaluate(spy, sched, demos, args, episodes=range(3))
    assert len(seen["a"]) == len(seen["b"]) > 0
    for xa, xb in zip(seen["a"], seen["b"], strict=True):
        assert torch.equal(xa, xb)


@pytest.mark.training
def test_smoke_run_metrics_and_determinism(tmp_path):
    res = run([*SMOKE, "--out", str(tmp_path / "a")], tmp_path)
    # The second run finds a demonstrations folder left by someone else: it must make its own.
    stale = tmp_path / "b" / "demos"
    stale.mkdir(parents=True)
    (stale / "leftover.txt").write_text("from another run")
    run([*SMOKE, "--out", str(tmp_path / "b")], tmp_path)
    assert not (stale / "leftover.txt").exists(), "a stale demos folder was reused"
    assert_no_progress_bar(res)
    assert_pictures(tmp_path / "a", res, {"toy_diffusion": d.TOY_ITERS,
                                          "toy_regressor": d.TOY_ITERS, "policy": 2})
    for name in PICTURES:  # the pictures are as reproducible as the numbers
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    history = json.loads((tmp_path / "a" / "losses.json").read_text())
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    for key in ("config", "toy_diffusion_mean_radius", "toy_diffusion_ring_hit",
                "toy_diffusion_modes_covered", "toy_regress_mean_radius", "toy_regress_ring_hit",
                "toy_regress_modes_covered", "toy_final_loss", "final_train_loss", "success_rate",
                "success_ci95", "mean_return", "baseline_success_rate", "baseline_mean_return",
                "baseline_success_ci95", "schedule_final_acp", "provenance"):
        assert key in a, key
    assert a["config"]["eval_episodes"] == 3 and a["demo_episodes"] == b["demo_episodes"] == 3
    assert set(a["provenance"]) >= {"code_sha256", "wall_time_s", "torch"}
    a.pop("provenance"), b.pop("provenance")
    assert a == b, "same seed and arguments must give identical metrics"
    text_a = (tmp_path / "a" / "metrics.json").read_text().split('"provenance"')[0]
    text_b = (tmp_path / "b" / "metrics.json").read_text().split('"provenance"')[0]
    assert text_a == text_b, "byte-identical outside the provenance key"
    assert a["final_train_loss"] == history["policy"]["values"][-1]
    toy = history["toy_diffusion"]["values"]
    assert a["toy_final_loss"] == pytest.approx(sum(toy[-100:]) / 100, rel=1e-5)


@pytest.mark.training
def test_toy_only_runs_the_toy_and_rerun_records_or_says_how_to_install(tmp_path):
    res = run(["--toy-only", "--rerun", "--denoising_steps", "10", "--model_dim", "32", "--out",
               str(tmp_path)], tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert "toy_diffusion_ring_hit" in m and "success_rate" not in m
    assert not (tmp_path / "demos").exists()
    assert "toy (" in res.stdout
    assert_no_progress_bar(res)
    assert_pictures(tmp_path, res, {"toy_diffusion": d.TOY_ITERS, "toy_regressor": d.TOY_ITERS})
    try:
        import rerun  # noqa: F401  (the optional extra)
    except ImportError:
        assert "rerun-sdk is not installed" in res.stderr and "pip install" in res.stderr
        recording = []
    else:
        assert (tmp_path / "diffusion.rrd").stat().st_size > 10_000
        recording = ["diffusion.rrd"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["metrics.json", *PICTURES,
                                                                 *recording])


@pytest.mark.training
def test_bad_data_folder_says_how_to_make_one(tmp_path):
    (tmp_path / "junk").mkdir()
    res = run([*SMOKE, "--data", str(tmp_path / "junk"), "--out", str(tmp_path / "o")], tmp_path,
              check=False)
    assert res.returncode != 0
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("error:") and "python -m reference.pusht.demos" in last
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "o" / "metrics.json").exists()


@pytest.mark.training
def test_nonsense_flags_are_argparse_errors(tmp_path, capsys):
    res = run(["--denoising_steps", "0", "--out", str(tmp_path)], tmp_path, check=False)
    assert res.returncode == 2 and "usage:" in res.stderr  # as typed at a shell
    for bad in (["--eval_episodes", "-1"], ["--break", "x"]):  # the same parser, in process
        with pytest.raises(SystemExit) as stop:
            d.parse_args([*bad, "--out", str(tmp_path)])
        assert stop.value.code == 2 and "usage:" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.training
def test_interrupted_run_leaves_old_metrics_intact(tmp_path):
    (tmp_path / "metrics.json").write_text('{"old": true}\n')
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # the toy's line arrives when it is printed
    # Ctrl-C reaches the run as at a terminal even when the suite itself was started in the
    # background (`make test &`): a shell starts background jobs with SIGINT ignored, and a
    # Python started with it ignored keeps ignoring it.
    proc = subprocess.Popen([sys.executable, "reference/diffusion.py", "--out", str(tmp_path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Interrupt while the demonstrations are being written, found by watching for them rather
    # than after a fixed delay: on a busy machine `import torch` alone can outlast one.
    try:
        assert select.select([proc.stdout], [], [], 300)[0], "the toy never finished"
        assert proc.stdout.readline().startswith("toy ("), "the toy's line comes first"
        deadline = time.monotonic() + 300
        while not list(tmp_path.glob(".demos.partial-*")) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert list(tmp_path.glob(".demos.partial-*")), "the demo phase never started"
    finally:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    assert (tmp_path / "metrics.json").read_text() == '{"old": true}\n'
    assert not list(tmp_path.glob(".metrics.json.tmp*"))
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["metrics.json"], f"no half-written demos may remain: {left}"


def test_write_json_atomic_leaves_no_half_file(tmp_path, monkeypatch):
    target = tmp_path / "metrics.json"
    target.write_text("old")

    def boom(*a, **k):
        raise KeyboardInterrupt

    from reference import atomic
    monkeypatch.setattr(atomic.os, "replace", boom)  # the one atomic writer plumbing uses
    with pytest.raises(KeyboardInterrupt):
        plumbing.write_json_atomic(target, {"x": 1.0})
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"], "no temporary file left"
