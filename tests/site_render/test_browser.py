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
from tests import ROOT
from tests.site_render.test_page import FAKE_METADATA, make_project

SHOTS = ROOT / "build" / "screenshots"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]


def fingerprints_by_hand(path: Path) -> dict[str, str]:
    """The region contract (ARCHITECTURE.md, "Contracts") recomputed line by line, without
    site_render."""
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


def open_page(browser, url: str, js: bool, width: int = 1200):
    context = browser.new_context(java_script_enabled=js, viewport={"width": width, "height": 900},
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
    shown = page.locator("code.fp-full").all_inner_texts()[:len(expected)]
    assert shown == list(expected.values())
    for panel in page.locator("figure.code-panel").all():
        title = panel.locator(".code-title").inner_text()
        region = title.split("#", 1)[1]
        assert panel.locator("code.fp").inner_text() == expected[region][:10]
        assert panel.is_visible()


def replay_state(page) -> list[list[float]]:
    """Where SVG animation has put each visible table's block and pusher (screen matrix)."""
    return page.locator(".pusht-view").evaluate_all("""views => views
        .filter(v => v.offsetParent !== null).map(v => v.querySelector("svg.pusht")).map(s => {
        const b = s.querySelector("g.block").getCTM();
        const p = s.querySelector("circle.pusher").getCTM();
        return [s.getCurrentTime(), b.a, b.b, b.e, b.f, p.e, p.f]; })""")


def shown_steps(page, panel: str) -> list[str]:
    return [v.get_attribute("data-steps") for v in page.locator(f".{panel}-view").all()
            if v.is_visible()]


def visible_diffusion_points(page) -> list[tuple[str, str]]:
    views = [v for v in page.locator(".ring-view").all() if v.is_visible()]
    assert len(views) == 1
    return views[0].locator("g.cloud.diffusion circle").evaluate_all(
        "cs => cs.map(c => [c.getAttribute('cx'), c.getAttribute('cy')])")


@pytest.mark.parametrize("js", [False, True], ids=["js-off", "js-on"])
def test_the_steps_controls_switch_ring_and_pusht_views_without_script(browser, real_page, js):
    context, page, requests = open_page(browser, real_page, js=js)
    try:
        assert page.evaluate("document.documentElement.className") == ("js" if js else "no-js")
        assert page.locator("#ring-target-pts circle").count() == 300
        assert page.locator("#ring-regression-pts circle").count() == 300
        # The ring: one view at a time, the full budget first; the labels switch it.
        assert shown_steps(page, "ring") == ["100"]
        at = {"100": visible_diffusion_points(page)}
        panel = page.locator(".ring-panel")
        shots = {"100": shot(panel, f"{'js' if js else 'nojs'}-ring-100.png")}
        for k in ("2", "10"):
            page.locator(f'label[for="ring-steps-{k}"]').click()
            assert shown_steps(page, "ring") == [k]
            assert page.locator(f"#ring-steps-{k}").is_checked()
            at[k] = visible_diffusion_points(page)
            shots[k] = shot(panel, f"{'js' if js else 'nojs'}-ring-{k}.png")
        assert all(len(points) == 300 for points in at.values())
        assert len({tuple(map(tuple, points)) for points in at.values()}) == 3
        assert len({p.read_bytes() for p in shots.values()}) == 3
        # PushT: the same control; the shown replay runs by SVG animation alone.
        assert page.locator("svg.pusht").count() == 3
        assert shown_steps(page, "pusht") == ["100"]
        before = replay_state(page)
        pusht = page.locator(".pusht-panel")
        first = shot(pusht, f"{'js' if js else 'nojs'}-pusht-100-a.png")
        time.sleep(1.5)
        after = replay_state(page)
        second = shot(pusht, f"{'js' if js else 'nojs'}-pusht-100-b.png")
        assert len(before) == len(after) == 1
        for old, new in zip(before, after, strict=True):  # the clock runs, the scene moves
            assert new[0] > old[0] + 1.0, (old, new)
            assert new[1:] != old[1:], "the SMIL replay moved neither the block nor the pusher"
        assert first.read_bytes() != second.read_bytes()
        page.locator('label[for="pusht-steps-2"]').click()
        assert shown_steps(page, "pusht") == ["2"]
        assert "2 denoising steps" in page.locator(".pusht-view[data-steps='2'] figcaption"
                                                   ).inner_text()
        shot(pusht, f"{'js' if js else 'nojs'}-pusht-2.png")
        assert_fingerprints(page)
        for reveal in page.locator("details.reveal").all():
            assert reveal.get_attribute("open") is None
        shot(page, f"{'js' if js else 'nojs'}-page.png", full_page=True)
        assert requests == [real_page], requests  # self-contained: nothing else is fetched
    finally:
        context.close()


def test_answer_lines_are_folded_until_opened(browser, real_page):
    context, page, _ = open_page(browser, real_page, js=False)
    try:
        core = page.locator("#code-core")
        folds = core.locator("details.answer")
        assert folds.count() == 2
        for fold, exercise, name in ((folds.nth(0), "ex3", "q_sample"),
                                     (folds.nth(1), "ex4", "posterior_mean")):
            assert fold.get_attribute("open") is None
            summary = fold.locator("summary").inner_text()
            assert exercise in summary and f"def {name}(" in summary
            code = fold.locator("pre")
            assert not code.is_visible()  # the answer is not on screen until asked for
            fold.locator("summary").click()
            assert code.is_visible() and code.inner_text().startswith(f"def {name}(")
    finally:
        context.close()


MATH_GEOMETRY = """() => [...document.querySelectorAll("math")].map(m => {
    let col = m.parentElement;
    while (getComputedStyle(col).display.startsWith("inline")) col = col.parentElement;
    const r = m.getBoundingClientRect(), c = col.getBoundingClientRect();
    const box = m.closest(".math");
    const style = getComputedStyle(m);
    return {text: m.textContent.slice(0, 40), display: m.getAttribute("display") || "inline",
            left: r.left - c.left, right: r.right - c.right, col: c.width,
            scroll: m.scrollWidth - m.clientWidth,
            boxScroll: box ? box.scrollWidth - box.clientWidth : 0,
            overflow: [style.overflowX, style.overflowY, box ? getComputedStyle(box).overflowX
                       : "visible"],
            font: parseFloat(style.fontSize),
            textFont: parseFloat(getComputedStyle(col).fontSize),
            family: style.fontFamily};
})"""


def math_problems(found: list[dict], width: int) -> list[str]:
    out = []
    for m in found:
        where = f"{width}px, {m['display']} math {m['text']!r}"
        # No scrollbar can appear (nothing scrolls), and no content is cut off sideways.
        if {"auto", "scroll"} & set(m["overflow"]):
            out.append(f"{where}: overflow {m['overflow']}")
        if m["scroll"] > 1 or m["boxScroll"] > 1:
            out.append(f"{where}: content wider than its box")
        if m["left"] < -1 or m["right"] > 1:
            out.append(f"{where}: outside its column ({m['left']:.0f}, {m['right']:.0f})")
        if not m["family"].startswith('"Chapter Math"'):
            out.append(f"{where}: font {m['family']}")
        if m["display"] == "inline" and not 1.0 <= m["font"] / m["textFont"] <= 1.25:
            out.append(f"{where}: {m['font']}px beside {m['textFont']}px text")
    return out


def test_the_math_geometry_check_catches_scrolling_and_overflowing_equations(browser,
                                                                            real_page):
    # JavaScript on: playwright's add_style_tag waits for a load event a script-less page
    # never fires.
    context, page, _ = open_page(browser, real_page, js=True, width=390)
    try:
        page.add_style_tag(content=".math { overflow-x: auto; } .math math[display=block] "
                           "{ font-size: 2.5em !important; } p math { font-family: serif; }")
        found = math_problems(page.evaluate(MATH_GEOMETRY), 390)
        assert any("overflow ['auto'" in p or "overflow ['visible', 'visible', 'auto']" in p
                   for p in found), found
        assert any("content wider than its box" in p for p in found), found
        assert any(": font serif" in p for p in found), found
    finally:
        context.close()


@pytest.mark.parametrize("width", [1280, 390])
def test_no_equation_scrolls_or_overflows_its_column(browser, real_page, width):
    context, page, _ = open_page(browser, real_page, js=False, width=width)
    try:
        page.evaluate("document.fonts.ready.then(() => true)")
        assert page.evaluate("document.fonts.check('16px \"Chapter Math\"')")
        found = page.evaluate(MATH_GEOMETRY)
        assert len(found) > 40 and sum(m["display"] == "block" for m in found) >= 4
        assert math_problems(found, width) == []
        # The page itself never scrolls sideways.
        assert page.evaluate("document.scrollingElement.scrollWidth <= window.innerWidth")
        tag = "desktop" if width > 600 else "phone"
        shot(page, f"{tag}-top.png")
        core = page.locator("#code-core")
        core.scroll_into_view_if_needed()
        shot(core, f"{tag}-core.png")
        shot(page.locator(".pusht-panel"), f"{tag}-pusht.png")
        display = page.locator("main > .math").nth(3)
        display.scroll_into_view_if_needed()
        shot(display, f"{tag}-posterior-mean.png")
        colophon = page.locator("#colophon")
        # Region names in the colophon never break inside a word on a phone.
        for name in page.locator(".fingerprints td:first-child code").all():
            box = name.bounding_box()
            assert box["height"] < 2 * float(name.evaluate(
                "e => parseFloat(getComputedStyle(e).lineHeight) || 20")), name.inner_text()
        shot(colophon, f"{tag}-colophon.png")
    finally:
        context.close()


def test_a_prediction_reveals_the_run_only_after_it_is_committed(browser, tmp_path):
    root = make_project(tmp_path)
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
