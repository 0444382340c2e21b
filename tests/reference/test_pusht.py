"""Tests for the PushT task: env, scripted expert, LeRobot demo round trip."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from reference.pusht import PushTEnv, expert_action
from reference.pusht.env import distance_to_tee
from tests import ROOT


def _set_state(env: PushTEnv, block: tuple, pusher: tuple) -> None:
    d = env.data
    for name, value in zip(("block_x", "block_y", "block_yaw"), block, strict=True):
        d.joint(name).qpos[0] = value
    for name, value in zip(("pusher_x", "pusher_y"), pusher, strict=True):
        d.joint(name).qpos[0] = value
    d.qvel[:] = 0.0
    mujoco.mj_forward(env.model, d)


def _run(env: PushTEnv, seed: int, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs = [env.reset(seed)]
    rewards = []
    for a in actions:
        o, r, done, _ = env.step(a)
        obs.append(o)
        rewards.append(r)
        if done:
            break
    return np.stack(obs), np.array(rewards)


# ----------------------------------------------------------------------------- env
def test_constants_and_shapes():
    assert (PushTEnv.MAX_STEPS, PushTEnv.OBS_DIM, PushTEnv.ACT_DIM) == (300, 10, 2)
    env = PushTEnv()
    obs = env.reset(3)
    assert obs.shape == (10,) and obs.dtype == np.float32
    obs, reward, done, info = env.step(np.zeros(2))
    assert obs.shape == (10,) and obs.dtype == np.float32
    assert isinstance(reward, float) and isinstance(done, bool)
    assert {"success", "pos_err", "ang_err", "steps"} <= set(info)
    assert info["steps"] == 1 and info["success"] is False
    assert 0.0 <= info["ang_err"] <= math.pi


def test_same_seed_same_episode():
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(60, 2))
    a_obs, a_rew = _run(PushTEnv(), 11, actions)
    b_obs, b_rew = _run(PushTEnv(), 11, actions)
    assert np.array_equal(a_obs, b_obs) and np.array_equal(a_rew, b_rew)
    # and the same env object reused after another episode
    env = PushTEnv()
    _run(env, 5, actions)
    c_obs, c_rew = _run(env, 11, actions)
    assert np.array_equal(a_obs, c_obs) and np.array_equal(a_rew, c_rew)
    # a different seed is a different episode
    assert not np.array_equal(PushTEnv().reset(12), a_obs[0])


def test_obs_matches_poses():
    env = PushTEnv()
    obs = env.reset(4)
    for _ in range(20):
        obs, *_ = env.step([0.4, -0.3])
    p = env.poses()
    assert set(p) == {"block", "pusher", "target"}
    bx, by, yaw = p["block"]
    assert np.allclose(obs[:2], p["pusher"], atol=1e-6)
    assert np.allclose(obs[2:6], [bx, by, math.sin(yaw), math.cos(yaw)], atol=1e-6)
    assert p["target"] == (0.0, 0.0, 0.0)
    assert -math.pi <= yaw < math.pi


def test_reset_distribution():
    env = PushTEnv()
    radii, yaws = [], []
    for seed in range(300):
        obs = env.reset(seed)
        px, py, bx, by, s, c = (float(v) for v in obs[:6])
        r = math.hypot(bx, by)
        radii.append(r)
        yaws.append(math.atan2(s, c))
        assert 0.10 - 1e-6 <= r <= 0.24 + 1e-6
        assert max(abs(px), abs(py)) <= 0.32 + 1e-6
        assert math.hypot(px - bx, py - by) > 0.13
        # the pusher never starts inside (or touching) the T
        assert distance_to_tee(px, py, bx, by, math.atan2(s, c)) > 0.015
        assert np.allclose(obs[6:], [0.0, 0.0, 0.0, 1.0])
    # the draws actually spread over their ranges
    assert min(radii) < 0.12 and max(radii) > 0.22
    assert min(yaws) < -2.8 and max(yaws) > 2.8


def test_target_numbers_constant():
    env = PushTEnv()
    first = env.reset(8)
    tail = first[6:].copy()
    rng = np.random.default_rng(1)
    for _ in range(100):
        obs, _, done, _ = env.step(rng.uniform(-1, 1, size=2))
        assert np.array_equal(obs[6:], tail)
        if done:
            break
    assert np.array_equal(tail, np.array([0, 0, 0, 1], dtype=np.float32))


def test_action_clipped():
    big = np.tile([[7.0, -3.0]], (15, 1))
    unit = np.tile([[1.0, -1.0]], (15, 1))
    a_obs, a_rew = _run(PushTEnv(), 2, big)
    b_obs, b_rew = _run(PushTEnv(), 2, unit)
    assert np.array_equal(a_obs, b_obs) and np.array_equal(a_rew, b_rew)
    # and the command is a velocity: full speed moves the pusher about 0.1 m per step
    env = PushTEnv()
    env.reset(0)
    _set_state(env, (0.0, 0.0, 0.0), (-0.3, -0.3))
    for _ in range(3):
        obs, *_ = env.step([1.0, 0.0])
    assert 0.2 < obs[0] + 0.3 < 0.32 and abs(obs[1] + 0.3) < 1e-3


def test_success_bookkeeping():
    env = PushTEnv()
    env.reset(0)
    # block 1 cm and 0.1 rad off the target, pusher far away and still
    _set_state(env, (0.01, 0.0, 0.1), (0.3, 0.3))
    rewards, dones = [], []
    for step in range(1, 6):
        _, r, done, info = env.step([0.0, 0.0])
        rewards.append(r)
        dones.append(done)
        assert info["steps"] == step
        assert info["pos_err"] == pytest.approx(0.01, abs=1e-6)
        assert info["ang_err"] == pytest.approx(0.1, abs=1e-6)
        assert info["success"] is (step == 5)
    assert dones == [False, False, False, False, True]
    base = -0.5 * (0.01 / 0.5 + 0.1 / math.pi)
    assert np.allclose(rewards[:4], base, atol=1e-6)
    assert rewards[4] == pytest.approx(base + 1.0, abs=1e-6)
    # stepping past the end: still done, bonus never paid again
    _, r, done, info = env.step([0.0, 0.0])
    assert done and info["success"] and r == pytest.approx(base, abs=1e-6)


def test_hold_resets_when_leaving_tolerance():
    env = PushTEnv()
    env.reset(0)
    _set_state(env, (0.0, 0.0, 0.0), (0.3, 0.3))
    for _ in range(4):
        *_, info = env.step([0.0, 0.0])
    assert info["hold"] == 4
    _set_state(env, (0.05, 0.0, 0.0), (0.3, 0.3))  # out of tolerance: the count restarts
    _, _, done, info = env.step([0.0, 0.0])
    assert info["hold"] == 0 and not done
    _set_state(env, (0.0, 0.0, 0.0), (0.3, 0.3))
    for _ in range(4):
        _, _, done, info = env.step([0.0, 0.0])
        assert not done
    _, _, done, info = env.step([0.0, 0.0])
    assert done and info["success"]


def test_angle_error_wraps():
    env = PushTEnv()
    env.reset(0)
    for yaw, want in ((3.0, 3.0), (-3.0, 3.0), (2 * math.pi - 0.1, 0.1), (-0.5, 0.5)):
        _set_state(env, (0.0, 0.0, yaw), (0.3, 0.3))
        assert env.errors()[1] == pytest.approx(want, abs=1e-9)


def test_episode_ends_at_max_steps():
    env = PushTEnv()
    env.reset(1)
    for step in range(1, PushTEnv.MAX_STEPS + 1):
        _, _, done, info = env.step([0.0, 0.0])
        assert done is (step == PushTEnv.MAX_STEPS)
    assert info["steps"] == 300 and not info["success"]


def test_import_is_light():
    code = (
        "import sys, reference.pusht\n"
        "print(sorted(m for m in ('torch', 'lerobot', 'datasets') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"


# -------------------------------------------------------------------------- expert
def test_expert_action_contract():
    env = PushTEnv()
    obs = env.reset(0)
    a = expert_action(obs)
    assert a.shape == (2,) and a.dtype == np.float32
    assert np.all(np.abs(a) <= 1.0)
    assert np.array_equal(a, expert_action(obs.copy()))  # a function of the observation
    noisy1 = expert_action(obs, np.random.default_rng(3), noise=0.3)
    noisy2 = expert_action(obs, np.random.default_rng(3), noise=0.3)
    assert np.array_equal(noisy1, noisy2) and not np.array_equal(noisy1, a)
    with pytest.raises(ValueError):
        expert_action(obs, None, noise=0.1)


@pytest.mark.training
def test_expert_solves_the_task():
    from reference.pusht.demos import rollout_expert

    episodes = [rollout_expert(seed) for seed in range(100)]
    successes = sum(ep["success"] for ep in episodes)
    lengths = [ep["length"] for ep in episodes]
    assert successes >= 95, f"expert succeeded on {successes}/100 seeds"
    assert np.median(lengths) < 150
    for ep in episodes[:5]:
        n = ep["length"]
        assert ep["obs"].shape == (n, 10) and ep["obs"].dtype == np.float32
        assert ep["action"].shape == (n, 2) and ep["action"].dtype == np.float32
    # the recorded observations are the env's: replaying the actions reproduces them
    ep = episodes[0]
    obs, _ = _run(PushTEnv(), 0, ep["action"])
    assert np.array_equal(obs[: ep["length"]], ep["obs"])


@pytest.mark.training
def test_expert_recovers_from_action_noise():
    from reference.pusht.demos import rollout_expert

    wins = sum(rollout_expert(seed, noise=0.1)["success"] for seed in range(20))
    assert wins >= 18


# --------------------------------------------------------------------------- demos
@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The same 3-episode dataset written twice, plus the rollouts it should hold."""
    from reference.pusht.demos import rollout_expert, write_demos

    base = tmp_path_factory.mktemp("demos")
    calls = []
    first = write_demos(base / "a", episodes=3, seed=40, progress=lambda d, n: calls.append((d, n)))
    second = write_demos(base / "b", episodes=3, seed=40)
    rollouts = [rollout_expert(40 + i) for i in range(3)]
    return {"base": base, "a": first, "b": second, "calls": calls, "rollouts": rollouts}


@pytest.fixture(autouse=True)
def _private_hf_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf-cache"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


@pytest.mark.training
def test_demo_round_trip(written):
    from reference.pusht.demos import load_demos

    assert written["a"] == written["base"] / "a"
    assert written["calls"] == [(1, 3), (2, 3), (3, 3)]
    assert (written["a"] / "meta" / "info.json").is_file()
    data = load_demos(written["a"])
    rollouts = written["rollouts"]
    obs = np.concatenate([r["obs"] for r in rollouts])
    # lerobot/pusht's keypoint layout: the pusher apart from the block and target
    assert np.array_equal(data["state"], obs[:, :2])
    assert np.array_equal(data["environment_state"], obs[:, 2:])
    assert np.array_equal(data["action"], np.concatenate([r["action"] for r in rollouts]))
    for key in ("next_reward", "next_done", "next_success"):
        assert np.array_equal(data[key], np.concatenate([r[key] for r in rollouts])), key
    assert data["next_reward"].dtype == np.float32 and data["next_done"].dtype == bool
    want_index = np.concatenate([np.full(r["length"], i) for i, r in enumerate(rollouts)])
    assert data["episode_index"].dtype == np.int64
    assert np.array_equal(data["episode_index"], want_index)
    assert data["state"].dtype == np.float32 and data["action"].dtype == np.float32
    info = json.loads((written["a"] / "meta" / "info.json").read_text())
    assert info["fps"] == 10 and info["robot_type"] == "pusher_2d"
    features = info["features"]
    assert features["observation.state"]["names"] == ["pusher_x", "pusher_y"]
    assert features["observation.environment_state"]["names"][:2] == ["tee_x", "tee_y"]
    assert features["action"]["names"] == ["pusher_vx", "pusher_vy"]
    assert {k: features[k]["dtype"] for k in ("next.reward", "next.done", "next.success")} == {
        "next.reward": "float32", "next.done": "bool", "next.success": "bool"}
    args = json.loads((written["a"] / "z2r_demo_args.json").read_text())
    assert args["episodes"] == 3 and args["seed"] == 40
    assert args["expert_successes"] == sum(r["success"] for r in rollouts)
    assert args["frames"] == len(data["state"])


@pytest.mark.training
def test_next_columns_follow_each_episode(written):
    """next.* says what the frame's action led to: done only on an episode's last frame,
    success only where the expert's episode ended in success, and the env's own rewards."""
    for i, ep in enumerate(written["rollouts"]):
        n = ep["length"]
        assert ep["next_done"].tolist() == [False] * (n - 1) + [True]
        assert ep["next_success"].tolist() == [False] * (n - 1) + [ep["success"]]
        assert math.isclose(float(ep["next_reward"].astype(np.float64).sum()), ep["return"],
                            rel_tol=1e-5)
        _, rewards = _run(PushTEnv(), 40 + i, ep["action"])
        assert np.array_equal(rewards.astype(np.float32), ep["next_reward"])


@pytest.mark.training
def test_demos_are_reproducible(written):
    from reference.pusht.demos import FEATURES, load_demos

    a, b = load_demos(written["a"]), load_demos(written["b"])
    assert len(a) == len(FEATURES) + 1  # every feature, and episode_index
    for key in a:
        assert np.array_equal(a[key], b[key]), key


def _parquet_contents(path: Path):
    """A parquet file's table and its stored features, minus `datasets`' cache fingerprint."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    info = json.loads((table.schema.metadata or {}).get(b"huggingface", b"{}"))
    info.pop("fingerprint", None)
    return table.replace_schema_metadata(None), info


@pytest.mark.training
def test_skipping_embed_images_stores_the_same_dataset(written, tmp_path, monkeypatch):
    """The writer skips lerobot's per-frame embed_images (there are no images): a dataset
    written with lerobot's own step holds the same files, value for value."""
    from reference.pusht import demos

    monkeypatch.setattr(demos, "_embed_images_if_any", lambda embed_images: embed_images)
    theirs = demos.write_demos(tmp_path / "theirs", episodes=3, seed=40)
    files = sorted(f.relative_to(theirs) for f in theirs.rglob("*") if f.is_file())
    assert files == sorted(f.relative_to(written["a"]) for f in written["a"].rglob("*")
                           if f.is_file())
    assert any(f.suffix == ".parquet" and f.parts[0] == "data" for f in files)
    for f in files:
        ours_file, theirs_file = written["a"] / f, theirs / f
        if f.suffix == ".parquet":
            (ours, our_info), (their, their_info) = map(_parquet_contents, (ours_file, theirs_file))
            assert ours.equals(their) and ours.schema == their.schema and our_info == their_info
        else:
            assert ours_file.read_bytes() == theirs_file.read_bytes(), f


def test_embed_images_still_runs_when_there_are_images():
    import datasets
    from lerobot.datasets import lerobot_dataset

    from reference.pusht import demos

    calls = []
    embed = demos._embed_images_if_any(lambda ds: calls.append(ds) or ds)
    plain = datasets.Dataset.from_dict({"x": [1.0, 2.0]})
    images = datasets.Dataset.from_dict({"img": [None]}).cast_column("img", datasets.Image())
    assert embed(plain) is plain and calls == []
    assert embed(images) is images and calls == [images]
    original = lerobot_dataset.embed_images
    with demos._offline_lerobot():
        assert lerobot_dataset.embed_images is not original
    assert lerobot_dataset.embed_images is original, "restored on leaving"


@pytest.mark.training
def test_write_refuses_existing_folder(written):
    from reference.pusht.demos import write_demos

    with pytest.raises(FileExistsError, match="already exists"):
        write_demos(written["a"], episodes=1, seed=0)


def test_interrupted_write_leaves_nothing(tmp_path):
    from reference.pusht.demos import write_demos

    def stop(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_demos(tmp_path / "demos", episodes=4, seed=0, progress=stop)
    assert [p.name for p in tmp_path.iterdir() if p.name != "hf-cache"] == []


@pytest.mark.parametrize("kind", ["empty", "missing", "bad_info", "wrong_features", "old_layout"])
def test_load_rejects_non_dataset(tmp_path, kind):
    from reference.pusht.demos import load_demos

    root = tmp_path / "not-demos"
    if kind != "missing":
        root.mkdir()
    if kind == "bad_info":
        (root / "meta").mkdir()
        (root / "meta" / "info.json").write_text("{not json")
    if kind == "wrong_features":
        (root / "meta").mkdir()
        features = {"observation.state": {"dtype": "float32", "shape": [4]}}
        (root / "meta" / "info.json").write_text(json.dumps({"features": features}))
    if kind == "old_layout":  # this project's earlier layout: one 10-number state
        (root / "meta").mkdir()
        features = {"observation.state": {"dtype": "float32", "shape": [10]},
                    "action": {"dtype": "float32", "shape": [2]}}
        (root / "meta" / "info.json").write_text(json.dumps({"features": features}))
    with pytest.raises(ValueError, match=r"python -m reference\.pusht\.demos --episodes N"):
        load_demos(root)
    assert root.exists() == (kind != "missing")  # never creates the folder


def test_cli(tmp_path, capsys):
    from reference.pusht.demos import load_demos, main

    out = tmp_path / "cli-demos"
    assert main(["--episodes", "2", "--seed", "5", "--out", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "2 episodes" in summary and "expert success 2/2" in summary
    assert np.array_equal(np.unique(load_demos(out)["episode_index"]), [0, 1])
    with pytest.raises(SystemExit) as err:
        main(["--episodes", "0", "--out", str(tmp_path / "x")])
    assert err.value.code == 2


def test_cli_without_lerobot_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    """`pip install .` cannot bring lerobot (its pins conflict with our torch): the writer
    names the command that adds it, in one line, instead of an import traceback."""
    from reference.pusht.demos import main

    monkeypatch.setitem(sys.modules, "lerobot", None)  # as if it were not installed
    monkeypatch.setitem(sys.modules, "lerobot.datasets", None)
    assert main(["--episodes", "1", "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("error: lerobot is not installed; install it without its dependencies "
                       "(its torch pins conflict with ours; lock-overrides.txt): "
                       "pip install --no-deps lerobot==0.4.4")
    assert not (tmp_path / "d").exists()


# ------------------------------------------------------------------------- gymnasium
def test_gym_env_passes_gymnasiums_checker():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from reference.pusht.gym_env import ENV_ID, PushTGymEnv

    env = gymnasium.make(ENV_ID)
    assert isinstance(env.unwrapped, PushTGymEnv)
    assert env.spec.max_episode_steps == PushTEnv.MAX_STEPS
    check_env(env.unwrapped, skip_render_check=True)  # raises on any violation of the API
    assert env.observation_space.shape == (10,) and env.action_space.shape == (2,)
    # the "module:id" form imports the module first, as a fresh process would need
    other = gymnasium.make(f"reference.pusht.gym_env:{ENV_ID}")
    assert np.array_equal(other.reset(seed=3)[0], PushTEnv().reset(3))


def test_gym_env_is_pushtenv_behind_the_five_value_step():
    import gymnasium

    from reference.pusht.demos import rollout_expert
    from reference.pusht.gym_env import ENV_ID

    env = gymnasium.make(ENV_ID)
    ep = rollout_expert(7)
    obs, info = env.reset(seed=7)
    assert np.array_equal(obs, ep["obs"][0]) and info["is_success"] is False
    for t, action in enumerate(ep["action"]):
        obs, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert np.float32(reward) == ep["next_reward"][t]
        assert terminated == bool(ep["next_success"][t]) and not truncated
        assert info["is_success"] == terminated
    assert ep["success"] and terminated  # the expert solves seed 7: terminated, not truncated


def test_gym_env_truncates_at_the_step_limit():
    import gymnasium

    from reference.pusht.gym_env import ENV_ID

    env = gymnasium.make(ENV_ID)
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        steps += 1
    assert (steps, terminated, truncated) == (PushTEnv.MAX_STEPS, False, True)
    # without a seed, the episode seed comes from Gymnasium's generator: reproducible
    first = [env.reset(seed=5)[1]["episode_seed"], env.reset()[1]["episode_seed"]]
    again = [env.reset(seed=5)[1]["episode_seed"], env.reset()[1]["episode_seed"]]
    assert first == again and first[0] == 5 and first[1] != 5
