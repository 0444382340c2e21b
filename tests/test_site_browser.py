"""The built page in a real browser: Debian's headless chromium (installed by `make browser`),
driven by playwright, with JavaScript disabled and enabled. Screenshots go to
build/screenshots/ (git-ignored) for a human to look at."""

from __future__ import annotations

import hashlib
import re
import shutil
import time
from pathlib import Path

import pytest

from site_render.build import build
from tests.test_site_page import FAKE_METADATA, make_project

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "build" / "screenshots"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]


def fingerprints_by_hand(path: Path) -> dict[str, str]:
    """The DESIGN.md contract recomputed line by line, without site_render."""
    out, name, body = {}, None, []
    for line in path.read_text().replace("\r\n", "\n").split("\n"):
        if line.startswith("# --- region: "):
            name, body = line[len("# --- region: "):-len(" ---")], []
        elif line.startswith("# --- endregion: "):
            out[name] = hashlib.sha256("".join(body).encode()).hexdigest()
            name = None
        elif name is not None:
            body.append(line + "\n")
    return out


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail("chromium is not installed: run `make browser` (apt-get install chromium); "
                    "the page test needs a real browser")
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


EXPECTED: dict[str, str] = {}


@pytest.fixture(scope="module")
def real_page(tmp_path_factory) -> str:
    out = tmp_path_factory.mktemp("site")
    # Read right before the build: the file may be edited while the tests run.
    EXPECTED.update(fingerprints_by_hand(ROOT / "reference" / "diffusion.py"))
    return build(ROOT, out).path.as_uri()


def open_page(browser, url: str, js: bool):
    context = browser.new_context(java_script_enabled=js, viewport={"width": 1200, "height": 900},
                                  reduced_motion="no-preference")
    page = context.new_page()
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(url)
    return context, page, requests


def shot(locator_or_page, name: str, **kw) -> Path:
    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / name
    locator_or_page.screenshot(path=str(path), **kw)
    assert path.stat().st_size > 1000
    return path


def assert_fingerprints(page) -> None:
    expected = EXPECTED
    assert list(expected) == ["setup", "core", "toy", "data", "train", "eval", "report"]
    shown = page.locator("code.fp-full").all_inner_texts()
    assert shown == list(expected.values())
    for panel in page.locator("figure.code-panel").all():
        title = panel.locator(".code-title").inner_text()
        region = title.split("#", 1)[1]
        assert panel.locator("code.fp").inner_text() == expected[region][:10]
        assert panel.is_visible()


def replay_state(page) -> list[list[float]]:
    """Where SVG animation has put each table's block and pusher right now (screen matrix)."""
    return page.locator("svg.pusht").evaluate_all("""svgs => svgs.map(s => {
        const b = s.querySelector("g.block").getCTM();
        const p = s.querySelector("circle.pusher").getCTM();
        return [s.getCurrentTime(), b.a, b.b, b.e, b.f, p.e, p.f]; })""")


def test_without_javascript_every_panel_reads(browser, real_page):
    context, page, requests = open_page(browser, real_page, js=False)
    try:
        assert page.evaluate("document.documentElement.className") == "no-js"
        # The ring: three small multiples, each a full scatter; the control is hidden.
        views = page.locator(".ring-view")
        assert views.count() == 3
        for i in range(3):
            view = views.nth(i)
            assert view.is_visible() and view.bounding_box()["width"] > 200
            assert view.locator("g.cloud.diffusion circle").count() == 300
            assert view.locator("use").count() == 2  # target and regression clouds
        assert page.locator("#ring-target-pts circle").count() == 300
        assert page.locator("#ring-regression-pts circle").count() == 300
        assert not page.locator(".steps-control").is_visible()
        # PushT: two tables whose replay runs by SVG animation alone.
        tables = page.locator("svg.pusht")
        assert tables.count() == 2 and all(t.is_visible() for t in tables.all())
        assert page.locator("svg.pusht .target").count() == 2
        before = replay_state(page)
        pusht = page.locator(".pusht-panel")
        first = shot(pusht, "nojs-pusht-a.png")
        time.sleep(1.5)
        after = replay_state(page)
        second = shot(pusht, "nojs-pusht-b.png")
        for old, new in zip(before, after, strict=True):  # the clock runs, the scene moves
            assert new[0] > old[0] + 1.0, (old, new)
            assert new[1:] != old[1:], "the SMIL replay moved neither the block nor the pusher"
        assert first.read_bytes() != second.read_bytes()
        assert_fingerprints(page)
        for reveal in page.locator("details.reveal").all():
            assert reveal.is_visible() and reveal.get_attribute("open") is None
        shot(page.locator(".ring-panel"), "nojs-ring.png")
        shot(page, "nojs-page.png", full_page=True)
        assert requests == [real_page], requests  # self-contained: nothing else is fetched
    finally:
        context.close()


def visible_diffusion_points(page) -> list[tuple[str, str]]:
    view = page.locator(".ring-view.shown")
    assert view.count() == 1
    return view.locator("g.cloud.diffusion circle").evaluate_all(
        "cs => cs.map(c => [c.getAttribute('cx'), c.getAttribute('cy')])")


def test_with_javascript_the_steps_control_switches_the_samples(browser, real_page):
    context, page, requests = open_page(browser, real_page, js=True)
    try:
        assert page.evaluate("document.documentElement.className") == "js"
        assert page.locator(".steps-control").is_visible()
        visible = [v.get_attribute("data-steps") for v in page.locator(".ring-view").all()
                   if v.is_visible()]
        assert visible == ["100"]
        at_100 = visible_diffusion_points(page)
        panel = page.locator(".ring-panel")
        shot_100 = shot(panel, "js-ring-100.png")
        page.locator('[data-steps-button="2"]').click()
        assert page.locator(".ring-view.shown").get_attribute("data-steps") == "2"
        assert page.locator('[data-steps-button="2"]').get_attribute("aria-pressed") == "true"
        at_2 = visible_diffusion_points(page)
        assert len(at_2) == len(at_100) == 300 and at_2 != at_100
        shot_2 = shot(panel, "js-ring-2.png")
        assert shot_2.read_bytes() != shot_100.read_bytes()
        page.locator('[data-steps-button="10"]').click()
        assert visible_diffusion_points(page) not in (at_2, at_100)
        shot(panel, "js-ring-10.png")
        assert page.locator("svg.pusht").count() == 2
        shot(page.locator(".pusht-panel"), "js-pusht.png")
        assert_fingerprints(page)
        shot(page, "js-page.png", full_page=True)
        assert requests == [real_page], requests
    finally:
        context.close()


def test_a_prediction_reveals_the_run_only_after_it_is_committed(browser, tmp_path):
    root = make_project(tmp_path)
    (root / "graders").mkdir()
    (root / "graders/metadata.py").write_text(FAKE_METADATA)
    url = build(root, root / "site").path.as_uri()
    for js in (False, True):
        context, page, _ = open_page(browser, url, js=js)
        try:
            box = page.locator('fieldset.predict[data-exercise="ex1"]')
            reveal = page.locator('details.reveal[data-exercise="ex1"]')
            assert box.is_visible()
            if not js:  # closed, but there: the learner opens it when ready
                assert reveal.is_visible() and reveal.get_attribute("open") is None
                assert not page.locator("button.commit").is_visible()
                continue
            assert not reveal.is_visible()
            commit = box.locator("button.commit")
            assert commit.is_disabled()
            box.locator('input[value="B"]').check()
            commit.click()
            assert reveal.is_visible() and reveal.get_attribute("open") is not None
            assert reveal.locator(".choice-slot").first.inner_text() == "B"
            text = reveal.inner_text()
            assert "python -m graders predict ex1 B" in text
            assert "python -m graders check ex1" in text
            assert all(r.is_disabled() for r in box.locator("input").all())
            shot(page.locator("#exercise-ex1"), "js-predict-committed.png")
        finally:
            context.close()
    assert re.search("DEADBEEF", Path(url[len("file://"):]).read_text()) is None
