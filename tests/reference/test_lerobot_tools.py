"""LeRobot's own diffusion policy on our demos: its config built from our dataset's metadata,
then real training steps on the CPU with tiny dimensions (seconds). The full `lerobot-train`
run and `lerobot-dataset-viz` are in `make bench` (bench/lerobot.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reference.pusht import demos

TINY = {  # a U-Net of two small stages over a horizon of 8: a few thousand weights
    "n_obs_steps": 2, "horizon": 8, "n_action_steps": 4, "drop_n_last_frames": 3,
    "down_dims": (16, 32), "kernel_size": 3, "n_groups": 4, "diffusion_step_embed_dim": 16,
    "num_train_timesteps": 10, "device": "cpu",
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return demos.write_demos(tmp_path_factory.mktemp("lerobot") / "demos", episodes=2, seed=0)


@pytest.fixture(autouse=True)
def _offline_one_thread(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf-cache"))
    # tiny convolutions: a second thread only waits for a busy core (measured: 30x slower)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _policy_setup(root):
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    meta = LeRobotDatasetMetadata(demos.REPO_ID, root=root)
    features = dataset_to_policy_features(meta.features)
    outputs = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    inputs = {k: f for k, f in features.items() if k not in outputs}
    config = DiffusionConfig(input_features=inputs, output_features=outputs, **TINY)
    return meta, config


def test_policy_features_come_from_our_layout(dataset):
    from lerobot.configs.types import FeatureType

    with demos._offline_lerobot():
        meta, config = _policy_setup(dataset)
    assert meta.fps == 10
    assert {k: (f.type, f.shape) for k, f in config.input_features.items()} == {
        "observation.state": (FeatureType.STATE, (2,)),
        "observation.environment_state": (FeatureType.ENV, (8,)),
    }
    assert {k: f.shape for k, f in config.output_features.items()} == {"action": (2,)}
    # the check that failed on the old 10-number state: an environment state is an input
    config.validate_features()
    assert config.env_state_feature is not None and not config.image_features


def test_one_training_step_on_the_cpu(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    torch.manual_seed(0)
    with demos._offline_lerobot():
        meta, config = _policy_setup(dataset)
        deltas = {key: [i / meta.fps for i in config.observation_delta_indices]
                  for key in config.input_features}
        deltas["action"] = [i / meta.fps for i in config.action_delta_indices]
        data = LeRobotDataset(demos.REPO_ID, root=dataset, delta_timestamps=deltas,
                              video_backend=demos.VIDEO_BACKEND)
        loader = torch.utils.data.DataLoader(data, batch_size=8, shuffle=False)
        raw = next(iter(loader))
    assert raw["observation.environment_state"].shape == (8, 2, 8)
    assert raw["action"].shape == (8, 8, 2)
    policy = DiffusionPolicy(config)
    preprocess, postprocess = make_pre_post_processors(config, dataset_stats=meta.stats)
    batch = preprocess(raw)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)

    def loss_at_fixed_noise() -> torch.Tensor:
        torch.manual_seed(1)  # the same noise and timesteps: the loss is a function of weights
        return policy.forward(batch)[0]

    before = [p.detach().clone() for p in policy.parameters()]
    first = loss_at_fixed_noise()
    assert torch.isfinite(first) and first.item() > 0
    first.backward()
    optimizer.step()
    after = list(policy.parameters())
    moved = sum(not torch.equal(a, b.detach()) for a, b in zip(before, after, strict=True))
    assert moved > 0, "the optimizer step changed no weight"
    for _ in range(10):  # a few more steps on the same batch must lower its loss
        optimizer.zero_grad()
        loss_at_fixed_noise().backward()
        optimizer.step()
    with torch.no_grad():
        assert loss_at_fixed_noise().item() < first.item()

    # and it acts in our env: a Gymnasium observation split into the dataset's two states
    from reference.pusht.gym_env import PushTGymEnv

    policy.eval()
    policy.reset()
    obs, _ = PushTGymEnv().reset(seed=3)
    frame = {"observation.state": torch.from_numpy(obs[None, :2]),
             "observation.environment_state": torch.from_numpy(obs[None, 2:])}
    with torch.no_grad():
        action = postprocess(policy.select_action(preprocess(frame)))
    assert action.shape == (1, 2) and np.all(np.isfinite(action.numpy()))
