"""What a run leaves besides metrics.json: progress bars (a terminal only), losses.json and the
SVG pictures (reference/plumbing.py RunRecord, drawn by site_render/panels.py)."""

import io
import json
import os
import pty
import select
import xml.etree.ElementTree as ET

import pytest
import torch

from reference import plumbing
from site_render import panels

SVG = "{http://www.w3.org/2000/svg}"


class Terminal(io.StringIO):
    """A stream that says it is a terminal, and keeps what was drawn on it."""

    def isatty(self) -> bool:
        return True


def polylines(svg_text: str, cls: str) -> list[list[tuple[float, float]]]:
    root = ET.fromstring(svg_text.split("?>", 1)[1])  # parses, or the test fails here
    lines = [el for el in root.iter(f"{SVG}polyline") if el.get("class") == cls]
    return [[tuple(map(float, p.split(","))) for p in el.get("points").split()] for el in lines]


def clouds(svg_text: str) -> dict[str, int]:
    root = ET.fromstring(svg_text.split("?>", 1)[1])
    out = {}
    for group in root.iter(f"{SVG}g"):
        kind = group.get("class", "").split()
        if kind[:1] == ["cloud"]:
            out[kind[1]] = len(list(group.iter(f"{SVG}circle")))
    return out


def test_progress_bar_on_a_terminal_shows_count_rate_and_eta(monkeypatch):
    screen = Terminal()
    monkeypatch.setattr(plumbing.sys, "stderr", screen)
    seen = list(plumbing.progress_bar(range(40), "train", unit="epoch"))
    assert seen == list(range(40))
    text = screen.getvalue()
    last = text.rstrip("\n").split("\r")[-1]
    assert last.startswith("train: 100%") and "40/40" in last, last
    assert "epoch/s" in last and "<" in last, f"no rate or ETA in {last!r}"
    assert text.endswith("\n"), "a finished bar leaves its line"


def test_a_loop_that_breaks_closes_its_bar_where_it_stopped(monkeypatch):
    screen = Terminal()
    monkeypatch.setattr(plumbing.sys, "stderr", screen)
    steps = plumbing.progress_bar(range(300), "eval", unit="control step")
    running = 3
    for _ in steps:  # as evaluate(): the test comes first, so each finished step is counted
        if not running:
            break
        running -= 1
        steps.set_postfix_str(f"{running} episodes running")
    last = screen.getvalue().rstrip("\n").split("\r")[-1]
    assert "3/300" in last and "0 episodes running" in last, last
    assert screen.getvalue().endswith("\n")


def test_callback_progress_opens_and_closes_one_bar_per_phase(monkeypatch):
    screen = Terminal()
    monkeypatch.setattr(plumbing.sys, "stderr", screen)
    for done in range(1, 6):
        plumbing.progress("demos", done, 5)
    assert "demos" not in plumbing._CALLBACK_BARS, "the bar closes at the last report"
    for done in (1, 2):  # a second phase under the same label starts a new bar
        plumbing.progress("demos", done, 4)
    plumbing.close_progress()
    lines = [line.split("\r")[-1] for line in screen.getvalue().split("\n")[:-1]]
    assert [line.split("|")[0].strip() for line in lines] == ["demos: 100%", "demos:  50%"]
    assert "5/5" in lines[0] and "2/4" in lines[1]


def test_a_terminal_of_unknown_size_still_gets_a_bar(monkeypatch):
    """A fresh pty (what `script` or a CI runner gives) reports 0 x 0; tqdm would draw an
    empty line there."""
    master, slave = pty.openpty()
    try:
        assert os.get_terminal_size(slave) == (0, 0)
        with open(slave, "w", encoding="utf-8", closefd=False) as term:
            monkeypatch.setattr(plumbing.sys, "stderr", term)
            for _ in plumbing.progress_bar(range(3), "demos"):
                pass
        shown = b""
        while select.select([master], [], [], 2.0)[0]:
            chunk = os.read(master, 65536)
            shown += chunk
            if not chunk or b"\n" in shown:
                break
    finally:
        os.close(slave)
        os.close(master)
    assert b"demos: 100%" in shown and b"3/3" in shown, shown


def test_no_bar_when_stderr_is_not_a_terminal(monkeypatch):
    log = io.StringIO()  # isatty() is False: a file, a pipe, a test's capture
    monkeypatch.setattr(plumbing.sys, "stderr", log)
    assert sum(plumbing.progress_bar(range(50), "train")) == sum(range(50))
    for done in range(1, 4):
        plumbing.progress("demos", done, 3)
    assert log.getvalue() == ""


def test_adam_steps_only_when_asked_and_from_fresh_gradients():
    torch.manual_seed(0)
    layer = torch.nn.Linear(3, 1)
    opt = plumbing.Adam(layer.parameters(), lr=0.1)
    x = torch.randn(8, 3)
    before = layer.weight.detach().clone()
    layer(x).sum().backward()
    layer(x).sum().backward()  # accumulated: twice the gradient
    assert torch.equal(layer.weight, before), "backward() alone must not move the weights"
    opt.zero_grad()
    assert all(p.grad is None for p in layer.parameters())
    layer(x).sum().backward()
    grad = layer.weight.grad.clone()
    opt.step()
    # Adam's first step moves each weight by lr against the sign of its gradient.
    torch.testing.assert_close(layer.weight, before - 0.1 * grad.sign(), rtol=0, atol=1e-6)


def test_loss_curves_svg_draws_every_value_of_every_history():
    toy = [1.0 / (1 + i) for i in range(500)]
    policy = [0.9, 0.5, 0.4]
    text = panels.loss_curves_svg([("toy", "iteration", toy), ("policy", "epoch", policy)])
    raw = polylines(text, "raw")
    assert [len(line) for line in raw] == [500, 3]
    assert len(polylines(text, "smooth")) == 1, "only the long history is smoothed"
    ys = [y for _, y in raw[0]]
    assert ys == sorted(ys), "a falling loss is drawn falling (y grows downwards)"
    xs = [x for x, _ in raw[1]]
    assert xs[0] < xs[1] < xs[2]
    with pytest.raises(ValueError, match="no loss values"):
        panels.loss_curves_svg([("empty", "epoch", [])])


def test_loss_curves_svg_falls_back_to_linear_for_zero_losses():
    text = panels.loss_curves_svg([("flat", "epoch", [0.0, 0.0]), ("neg", "epoch", [-1.0, 1.0])])
    assert "log scale" not in text
    assert [len(line) for line in polylines(text, "raw")] == [2, 2]


def test_ring_svg_shows_each_cloud_with_its_points():
    text = panels.ring_svg({"target": [[1.0, 0.0]] * 7, "diffusion": [[0.0, 1.0]] * 5})
    assert clouds(text) == {"target": 7, "diffusion": 5}
    assert "diffusion samples: 5 points" in text


def test_run_record_writes_losses_and_pictures(tmp_path):
    record = plumbing.RunRecord(tmp_path)
    ring = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    record.ring({"target": ring, "diffusion": ring * 0.9, "regression": ring * 0}, None, [])
    record.losses({"toy_diffusion": [0.5, 0.25, 0.125]}, per="iteration")
    record.losses({"policy": [2.0, 1.0]}, per="epoch")
    written = record.write()
    assert [p.name for p in written] == ["losses.json", "losses.svg", "ring.svg"]
    history = json.loads((tmp_path / "losses.json").read_text())
    assert history == {"toy_diffusion": {"per": "iteration", "values": [0.5, 0.25, 0.125]},
                       "policy": {"per": "epoch", "values": [2.0, 1.0]}}
    svg = (tmp_path / "losses.svg").read_text()
    assert [len(line) for line in polylines(svg, "raw")] == [3, 2]
    assert clouds((tmp_path / "ring.svg").read_text()) == {"target": 3, "diffusion": 3,
                                                           "regression": 3}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["losses.json", "losses.svg",
                                                          "ring.svg"], "no temporary files"
