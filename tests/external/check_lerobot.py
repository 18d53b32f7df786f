#!/usr/bin/env python3
"""Loads a `pact export --format lerobot` dataset with LeRobot itself and checks it against
the recording's own summary (`pact inspect`), outside CI: LeRobot needs PyTorch.

    python -m venv /tmp/lerobot && /tmp/lerobot/bin/pip install lerobot==0.4.4
    printf '[vision]\nobservations = "pixels"\n' > /tmp/pixels.toml   # record the cameras
    target/release/pact demo --task pick-place --config /tmp/pixels.toml --out /tmp/demos.mcap
    target/release/pact export /tmp/demos.mcap --out /tmp/demos-lerobot
    /tmp/lerobot/bin/python tests/external/check_lerobot.py /tmp/demos-lerobot [--video-backend pyav]

It opens the folder as `LeRobotDataset` (metadata, the parquet data through Hugging Face
`datasets`, every video decoded at the frames' timestamps), reads every frame through
`__getitem__` and a PyTorch DataLoader, and checks shapes, dtypes, episode boundaries,
timestamps and that each camera's first and last frames of every episode decode, then fills
LeRobot's own HIL-SERL replay buffer from it, computes LeRobot's SAC grasp critic's loss on a
batch of it (the gather by the exported gripper index, the discrete penalty), and has LeRobot's
`delete_episodes` rebuild the statistics from the per-episode ones. With --reference (the same recording exported
with --cameras images) every decoded video frame is compared with its PNG. Exit status 0
means LeRobot loaded everything.
"""

import argparse
import json
import pathlib
import sys

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=pathlib.Path)
    parser.add_argument("--video-backend", default=None, help="pyav or torchcodec (LeRobot's default)")
    parser.add_argument(
        "--reference",
        type=pathlib.Path,
        help="the same recording exported with --cameras images: every video frame is compared with its lossless PNG "
        "(a frame decoded from the wrong timestamp differs far more than AV1's loss)",
    )
    args = parser.parse_args()

    info = json.loads((args.dataset / "meta/info.json").read_text())
    dataset = LeRobotDataset(repo_id=f"pact/{args.dataset.name}", root=args.dataset, video_backend=args.video_backend)
    print(dataset)
    assert dataset.num_episodes == info["total_episodes"], (dataset.num_episodes, info["total_episodes"])
    assert dataset.num_frames == info["total_frames"], (dataset.num_frames, info["total_frames"])
    fps = dataset.fps
    state_dim = info["features"]["observation.state"]["shape"][0]
    cameras = dataset.meta.camera_keys

    checked = 0
    for episode in range(dataset.num_episodes):
        row = dataset.meta.episodes[episode]
        start, end = row["dataset_from_index"], row["dataset_to_index"]
        assert end - start == row["length"], row
        for index in (start, end - 1) if cameras else range(start, end):
            item = dataset[index]
            assert item["episode_index"].item() == episode
            assert item["index"].item() == index
            assert item["frame_index"].item() == index - start
            assert abs(item["timestamp"].item() - (index - start) / fps) < 1e-4
            assert item["observation.state"].shape == (state_dim,), item["observation.state"].shape
            assert item["action"].shape == (7,) and item["action"].dtype == torch.float32
            assert item["task"] == row["tasks"][0], (item["task"], row["tasks"])
            for camera in cameras:
                frame = item[camera]
                height, width, _ = info["features"][camera]["shape"]
                assert frame.shape == (3, height, width), (camera, frame.shape)
                assert 0.0 <= frame.min().item() and frame.max().item() <= 1.0
                assert frame.std().item() > 0.01, f"{camera} frame {index} is flat"
            checked += 1
        last = dataset[end - 1]
        assert last["next.done"].item(), f"episode {episode} does not end done"

    if args.reference is not None:
        reference = LeRobotDataset(repo_id=f"pact/{args.reference.name}", root=args.reference)
        assert reference.num_frames == dataset.num_frames
        worst = 0.0
        for index in range(dataset.num_frames):
            item, expected = dataset[index], reference[index]
            for camera in cameras:
                error = (item[camera] - expected[camera]).abs().mean().item()
                worst = max(worst, error)
        assert worst < 0.03, f"a decoded frame differs from its PNG by {worst:.4f} on average"
        shifted = max(
            (dataset[i][camera] - reference[i + 1][camera]).abs().mean().item()
            for i in range(0, dataset.num_frames - 1, 7)
            for camera in cameras
        )
        print(f"video frames against their PNGs: worst mean abs error {worst:.4f} (one frame off: up to {shifted:.4f})")

    # Every row through a DataLoader, as a training script reads them (videos only at the
    # episodes' ends above: decoding every frame is slow and adds nothing).
    columns = dataset.hf_dataset.with_format(None)
    interventions = sum(columns["complementary_info.is_intervention"])
    takeovers = sum(columns["complementary_info.takeover_start"])
    loader = torch.utils.data.DataLoader(dataset.hf_dataset, batch_size=256)
    rows = sum(len(batch["index"]) for batch in loader)
    assert rows == dataset.num_frames, (rows, dataset.num_frames)
    stats = dataset.meta.stats
    for key in ("observation.state", "action"):
        assert stats[key]["mean"].shape == (info["features"][key]["shape"][0],), key
    for camera in cameras:
        assert stats[camera]["mean"].shape == (3, 1, 1), (camera, stats[camera]["mean"].shape)
    # LeRobot's own HIL-SERL replay buffer takes the dataset as its offline transitions
    # (state, action, next.reward, next.done, complementary_info.*).
    from lerobot.rl.buffer import ReplayBuffer

    buffer = ReplayBuffer.from_lerobot_dataset(
        dataset, device="cpu", state_keys=["observation.state", *cameras], use_drq=False
    )
    assert len(buffer) == dataset.num_frames, (len(buffer), dataset.num_frames)
    batch = buffer.sample(8)
    assert batch["action"].shape == (8, 7), batch["action"].shape
    assert "is_intervention" in batch["complementary_info"], batch["complementary_info"].keys()
    assert "discrete_penalty" in batch["complementary_info"], batch["complementary_info"].keys()
    # The gripper is LeRobot's discrete action (0 close, 1 stay, 2 open): its grasp critic
    # gathers Q-values by it (`round(action[:, -1])`). Every exported step holds a valid index.
    gripper = torch.tensor(columns["action"])[:, -1]
    assert ((gripper == 0) | (gripper == 1) | (gripper == 2)).all(), gripper.unique()
    # LeRobot's own SAC with a grasp critic (a 6-D continuous action plus the 3-way gripper, as
    # its HIL-SERL configs have it) takes a batch from the buffer and computes its discrete
    # critic's loss: the gather by the exported index and the penalty from
    # complementary_info.discrete_penalty, as lerobot.rl.learner calls it.
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.sac.configuration_sac import SACConfig
    from lerobot.policies.sac.modeling_sac import SACPolicy

    state_stats = dataset.meta.stats["observation.state"]
    config = SACConfig(
        input_features={"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(state_dim,))},
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(6,))},
        num_discrete_actions=3,
        dataset_stats={
            "observation.state": {"min": state_stats["min"].tolist(), "max": state_stats["max"].tolist()},
            "action": {"min": [-1.0] * 6, "max": [1.0] * 6},
        },
    )
    policy = SACPolicy(config)
    state_only = ReplayBuffer.from_lerobot_dataset(dataset, device="cpu", state_keys=["observation.state"], use_drq=False)
    sample = state_only.sample(64)
    penalised = int((sample["complementary_info"]["discrete_penalty"] != 0).sum())
    loss = policy.forward(
        {
            "action": sample["action"],
            "reward": sample["reward"],
            "state": sample["state"],
            "next_state": sample["next_state"],
            "done": sample["done"],
            "observation_feature": None,
            "next_observation_feature": None,
            "complementary_info": sample["complementary_info"],
        },
        model="discrete_critic",
    )["loss_discrete_critic"]
    assert torch.isfinite(loss), loss
    loss.backward()
    print(
        f"LeRobot's SAC grasp critic on a batch of 64: loss {loss.item():.4f}, gripper indices "
        f"{sorted(set(sample['action'][:, -1].round().long().tolist()))}, {penalised} penalised toggles"
    )
    # Each episode's own statistics (meta/episodes' stats/* columns) as LeRobot's dataset tools
    # read them: deleting the first episode recomputes meta/stats.json from the rest's.
    if dataset.num_episodes > 1:
        import shutil
        import tempfile

        from lerobot.datasets.dataset_tools import delete_episodes

        with tempfile.TemporaryDirectory() as scratch:
            kept = delete_episodes(dataset, episode_indices=[0], output_dir=pathlib.Path(scratch) / "kept", repo_id="pact/kept")
            rest = torch.tensor(columns["action"])[dataset.meta.episodes[0]["length"]:]
            mean = kept.meta.stats["action"]["mean"]
            assert torch.allclose(torch.as_tensor(mean, dtype=torch.float64), rest.double().mean(0), atol=1e-6), (mean, rest.mean(0))
            assert int(kept.meta.stats["action"]["count"][0]) == len(rest)
            for camera in cameras:
                assert kept.meta.stats[camera]["mean"].shape == (3, 1, 1), kept.meta.stats[camera]["mean"].shape
            shutil.rmtree(pathlib.Path(scratch) / "kept", ignore_errors=True)
        print(f"per-episode statistics: LeRobot's delete_episodes rebuilt the action mean of the {len(rest)} remaining frames")
    print(
        f"ok: {dataset.num_episodes} episodes, {dataset.num_frames} frames at {fps} fps, "
        f"{len(cameras)} cameras {cameras}, {interventions} intervention steps in {takeovers} takeovers; "
        f"{checked} items read through LeRobotDataset, {rows} rows through a DataLoader, "
        f"{len(buffer)} transitions in LeRobot's HIL-SERL ReplayBuffer"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
