"""The blessed figure files are internally consistent: the pictures' numbers are the first
seed's, the ranges are the min and max over seeds, the pooled PushT counts are sums with their
own Wilson interval (recomputed here independently of the reference code)."""

from __future__ import annotations

import json
import math

from tests import ROOT

RING = json.loads((ROOT / "chapter/figures/ring.json").read_text())
PUSHT = json.loads((ROOT / "chapter/figures/pusht.json").read_text())


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def leaves(node, prefix=()):
    for key, value in node.items():
        if isinstance(value, dict):
            yield from leaves(value, prefix + (key,))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            yield prefix + (key,), value


def walk(node, path):
    for key in path:
        node = node[key]
    return node


def test_five_seeds_and_the_pictures_are_the_first_one():
    assert list(RING["seeds"]) == list(PUSHT["seeds"]) == ["0", "1", "2", "3", "4"]
    assert RING["provenance"]["seeds"] == PUSHT["provenance"]["seeds"] == [0, 1, 2, 3, 4]
    first = RING["seeds"]["0"]
    for k in ("steps_2", "steps_10", "steps_100"):
        shown = {key: v for key, v in RING["diffusion"][k].items() if key != "points"}
        assert shown == first["diffusion"][k]
        assert len(RING["diffusion"][k]["points"]) == 300
        assert {key: v for key, v in PUSHT["policies"][k].items() if key != "rollout"} == \
            PUSHT["seeds"]["0"][k]


def test_ring_ranges_are_min_and_max_over_the_seeds():
    for path, _ in leaves(RING["seeds"]["0"]):
        values = [walk(RING["seeds"][s], path) for s in RING["seeds"]]
        assert walk(RING["across"], path) == [min(values), max(values)], path


def test_pooled_pusht_counts_are_sums_with_their_own_wilson_interval():
    for key, pooled in PUSHT["pooled"].items():
        runs = [PUSHT["seeds"][s][key] for s in PUSHT["seeds"]]
        assert pooled["successes"] == sum(r["successes"] for r in runs)
        assert pooled["episodes"] == sum(r["episodes"] for r in runs) == 250
        lo, hi = wilson(pooled["successes"], pooled["episodes"])
        assert math.isclose(pooled["success_ci95"][0], lo, abs_tol=1e-4)
        assert math.isclose(pooled["success_ci95"][1], hi, abs_tol=1e-4)
        mean = sum(r["mean_return"] * r["episodes"] for r in runs) / pooled["episodes"]
        assert math.isclose(pooled["mean_return"], mean, abs_tol=1e-2)
        for r in runs:
            assert r["successes"] == sum(r["episode_success"])
            assert tuple(round(v, 4) for v in wilson(r["successes"], r["episodes"])) == \
                tuple(r["success_ci95"])


def test_the_replays_start_from_the_same_pose_and_end_as_recorded():
    starts = {tuple(PUSHT["policies"][k]["rollout"]["block"][0])
              for k in ("steps_2", "steps_10", "steps_100")}
    assert len(starts) == 1
    for k in ("steps_2", "steps_10", "steps_100"):
        rollout = PUSHT["policies"][k]["rollout"]
        assert len(rollout["block"]) == rollout["control_steps"] + 1
        assert rollout["success"] == PUSHT["policies"][k]["episode_success"][
            PUSHT["shown_episode"]["episode"]]
