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

pytestmark = pytest.mark.browser  # what make quick leaves out (tests/conftest.py)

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


def open_folds(page) -> None:
    """Open every fold of predict-then-run outcomes the way a reader does: click its summary."""
    for fold in page.locator("details.outcome").all():
        if fold.get_attribute("open") is None:
            fold.locator("summary").first.click()
        assert fold.get_attribute("open") is not None


def replay_state(page) -> list[list[float]]:
    """Where SVG animation has put each visible table's block and pusher (screen matrix)."""
    return page.locator(".pusht-view").evaluate_all("""views => views
        .filter(v => getComputedStyle(v).visibility === "visible")
        .map(v => v.querySelector("svg.pusht")).map(s => {
        const b = s.querySelector("g.block").getCTM();
        const p = s.querySelector("circle.pusher").getCTM();
        return [s.getCurrentTime(), b.a, b.b, b.e, b.f, p.e, p.f]; })""")


def replay_moves(page, within_s: float = 40.0) -> tuple[list, list]:
    """The shown replay's state now and once the block or the pusher has moved. Each replay
    loops (31 s) from the page's load and ends in a still hold of up to 18 s, so this waits
    up to a loop and a bit; a replay frozen by the browser fails."""
    before = replay_state(page)
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        time.sleep(0.5)
        after = replay_state(page)
        assert len(after) == len(before) == 1
        if after[0][1:] != before[0][1:]:
            assert after[0][0] > before[0][0], (before, after)  # and its clock ran
            return before, after
    raise AssertionError(f"the SMIL replay moved neither the block nor the pusher in "
                         f"{within_s:.0f} s: {before}")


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
        # The ring and PushT panels show outcomes of the predict-then-run exercises (the PushT
        # captions give the two-step policy's success rate): folded until opened.
        assert not page.locator(".ring-panel").is_visible()
        assert not page.locator(".pusht-panel").is_visible()
        open_folds(page)
        assert page.locator(".pusht-panel").is_visible()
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
        # PushT: the same control; the shown replay runs by SVG animation alone, although its
        # SVG was hidden in a closed fold at first paint.
        assert page.locator("svg.pusht").count() == 3
        assert shown_steps(page, "pusht") == ["100"]
        pusht = page.locator(".pusht-panel")
        first = shot(pusht, f"{'js' if js else 'nojs'}-pusht-100-a.png")
        before, after = replay_moves(page)
        second = shot(pusht, f"{'js' if js else 'nojs'}-pusht-100-b.png")
        assert len(before) == len(after) == 1
        assert first.read_bytes() != second.read_bytes()
        page.locator('label[for="pusht-steps-2"]').click()
        assert shown_steps(page, "pusht") == ["2"]
        replay_moves(page)      # not shown at first paint, it runs once chosen too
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
    const box = m.closest(".math");
    // A box that scrolls clips the equation to itself; one that does not lets it stick out.
    const clips = box && getComputedStyle(box).overflowX !== "visible";
    const outer = (clips ? box : m).getBoundingClientRect(), c = col.getBoundingClientRect();
    const style = getComputedStyle(m);
    const tokens = [...m.querySelectorAll("mi, mn, mo")].filter(t => t.textContent.trim());
    return {text: m.textContent.slice(0, 40), display: m.getAttribute("display") || "inline",
            left: outer.left - c.left, right: outer.right - c.right, col: c.width,
            smallest: Math.min(...tokens.map(t => parseFloat(getComputedStyle(t).fontSize))),
            // scripts of scripts (math-depth 2, a subscript's subscript) are small by design
            shallow: Math.min(...tokens.filter(t => +getComputedStyle(t).mathDepth <= 1)
                                    .map(t => parseFloat(getComputedStyle(t).fontSize))),
            font: parseFloat(style.fontSize),
            textFont: parseFloat(getComputedStyle(col).fontSize),
            family: style.fontFamily};
})"""


def math_problems(found: list[dict], width: int) -> list[str]:
    out = []
    for m in found:
        where = f"{width}px, {m['display']} math {m['text']!r}"
        # Nothing sticks out of the text column: a wide display equation scrolls in its box.
        if m["left"] < -1 or m["right"] > 1:
            out.append(f"{where}: outside its column ({m['left']:.0f}, {m['right']:.0f})")
        if not m["family"].startswith('"Chapter Math"'):
            out.append(f"{where}: font {m['family']}")
        if m["display"] == "inline" and not 1.0 <= m["font"] / m["textFont"] <= 1.25:
            out.append(f"{where}: {m['font']}px beside {m['textFont']}px text")
        # Legible at any width: no glyph of a display equation below 12 px, scripts of scripts
        # aside, and none at all in the posterior means (ex4's equation, in the chapter and in
        # its card: the shrink-to-fit design drew it at 9 px on a phone).
        posterior_mean = m["text"].startswith("\u03bc")
        smallest = m["smallest"] if posterior_mean else m["shallow"]
        if m["display"] == "block" and smallest < 12:
            out.append(f"{where}: glyphs of {smallest:.1f}px")
    return out


SCROLLERS = """() => [...document.querySelectorAll("main pre, main table, main .math")]
    .filter(e => e.offsetParent !== null && e.scrollWidth > e.clientWidth + 1).map(e => {
    const s = getComputedStyle(e);
    return {what: e.tagName.toLowerCase() + "." + e.className,
            text: e.textContent.trim().slice(0, 30), overflow: s.overflowX,
            gradients: (s.backgroundImage.match(/gradient\\(/g) || []).length,
            attachment: s.backgroundAttachment};
})"""


def scroll_problems(found: list[dict], width: int) -> list[str]:
    """What scrolls sideways must say so by its style: the two scrolling covers (attachment
    local) over the two fixed shadows (attachment scroll)."""
    out = []
    for e in found:
        where = f"{width}px, {e['what']} {e['text']!r}"
        if e["overflow"] not in ("auto", "scroll"):
            out.append(f"{where}: wider than its box and overflow-x {e['overflow']}")
        if e["gradients"] < 4 or not {"local", "scroll"} <= set(e["attachment"].split(", ")):
            out.append(f"{where}: no scroll shadows ({e['gradients']} gradients, attachment "
                       f"{e['attachment']})")
    return out


def edge_shade(element) -> tuple[float, float]:
    """Mean brightness (0-255) of the 4-pixel strips at the left and right edges of what is
    on screen of an element, borders excluded."""
    import io

    from PIL import Image
    image = Image.open(io.BytesIO(element.screenshot())).convert("L")
    width, height = image.size
    inset = 2  # past a 1 px border, at any device scale

    def mean(x0: int) -> float:
        pixels = image.crop((x0, inset, x0 + 4, height - inset)).tobytes()  # one byte each
        return sum(pixels) / len(pixels)
    return mean(inset), mean(width - inset - 4)


FENCES = """() => [...document.querySelectorAll('mo[form="prefix"][fence="true"]')]
    .filter(o => o.textContent === "\\u2016").map(o => {
    const c = [...o.parentElement.children].find(k => k.getAttribute("form") === "postfix"
                                                  && k.textContent === "\\u2016");
    const a = o.getBoundingClientRect(), b = c.getBoundingClientRect();
    return {open: [a.top, a.height], close: [b.top, b.height],
            row: o.parentElement.getBoundingClientRect().height,
            font: parseFloat(getComputedStyle(o).fontSize)};
})"""

SPACING = """() => {
    const em = e => parseFloat(getComputedStyle(e).fontSize);
    const roots = [...document.querySelectorAll("msqrt")].map(r => {
        let next = r.nextElementSibling, space = 0;
        if (next && next.tagName.toLowerCase() === "mspace") {
            space = parseFloat(next.getAttribute("width")); next = next.nextElementSibling; }
        if (!next) return null;
        const overbar = r.firstElementChild.getBoundingClientRect().right;
        return {gap: (next.getBoundingClientRect().left - overbar) / em(r), written: space,
                text: r.textContent};
    }).filter(x => x);
    const sims = [...document.querySelectorAll("mo")].filter(o => o.textContent === "\\u223c")
        .map(o => {
        const a = o.previousElementSibling.getBoundingClientRect(),
              b = o.getBoundingClientRect(), c = o.nextElementSibling.getBoundingClientRect();
        return [(b.left - a.right) / em(o), (c.left - b.right) / em(o)]; });
    return {roots, sims};
}"""


def test_the_math_checks_catch_shrunk_overflowing_and_unmarked_equations(browser, real_page):
    # JavaScript on: playwright's add_style_tag waits for a load event a script-less page
    # never fires.
    context, page, _ = open_page(browser, real_page, js=True, width=390)
    try:
        open_folds(page)
        page.add_style_tag(content=".math math[display=block] { font-size: 0.45em !important; }"
                           " p math { font-family: serif; }")
        found = math_problems(page.evaluate(MATH_GEOMETRY), 390)
        assert any(": glyphs of " in p for p in found), found
        assert any(": font serif" in p for p in found), found
        page.add_style_tag(content=".math { overflow: visible !important; } "
                           ".math math[display=block] { font-size: 3em !important; } "
                           "pre, table { background: none !important; }")
        found = math_problems(page.evaluate(MATH_GEOMETRY), 390)
        assert any("outside its column" in p for p in found), found
        unmarked = scroll_problems(page.evaluate(SCROLLERS), 390)
        assert any("pre." in p and "no scroll shadows" in p for p in unmarked), unmarked
    finally:
        context.close()


@pytest.mark.parametrize("width", [1280, 390])
def test_equations_stay_legible_and_scrolling_blocks_say_so(browser, real_page, width):
    context, page, _ = open_page(browser, real_page, js=False, width=width)
    try:
        page.evaluate("document.fonts.ready.then(() => true)")
        assert page.evaluate("document.fonts.check('16px \"Chapter Math\"')")
        open_folds(page)
        found = page.evaluate(MATH_GEOMETRY)
        assert len(found) > 40 and sum(m["display"] == "block" for m in found) >= 4
        assert math_problems(found, width) == []
        means = [m for m in found if m["text"].startswith("\u03bc")]
        assert len(means) == 2 and all(m["smallest"] >= 12 and m["display"] == "block"
                                       for m in means), means
        # The page itself never scrolls sideways; what is wider scrolls in its own box and
        # shows it: shadows in its style, and a darker edge on the side with more to see.
        assert page.evaluate("document.scrollingElement.scrollWidth <= window.innerWidth")
        scrollers = page.evaluate(SCROLLERS)
        assert scroll_problems(scrollers, width) == []
        if width < 600:  # a phone: code lines and the seeds table do not fit
            kinds = {e["what"].split(".")[0] for e in scrollers}
            assert {"pre", "table"} <= kinds, scrollers
            for selector in ("#code-core pre", "table.ring-seeds"):
                box = page.locator(selector).first
                box.scroll_into_view_if_needed()
                # Each edge with and without the shadows (the element's gradients switched
                # off), so text cut off at an edge does not pass for a shadow: the edge with
                # more to see gets darker, the other stays as it was.
                shaded, plain = {}, {}
                for shadows, into in ((True, shaded), (False, plain)):
                    box.evaluate("(e, image) => { e.style.backgroundImage = image; }",
                                 "" if shadows else "none")
                    for end in ("start", "end"):
                        box.evaluate("e => { e.scrollLeft = 0; }" if end == "start" else
                                     "e => { e.scrollLeft = e.scrollWidth; }")
                        into[end] = edge_shade(box)
                box.evaluate("e => { e.style.backgroundImage = ''; e.scrollLeft = 0; }")
                (l1, r1), (l0, r0) = shaded["start"], plain["start"]
                assert r1 < r0 - 15 and abs(l1 - l0) < 3, (selector, shaded, plain)
                (l1, r1), (l0, r0) = shaded["end"], plain["end"]
                assert l1 < l0 - 15 and abs(r1 - r0) < 3, (selector, shaded, plain)
        # Norm bars: one pair per norm, of one size and height, no taller than the row.
        fences = page.evaluate(FENCES)
        assert len(fences) >= 2
        for f in fences:
            assert abs(f["open"][1] - f["close"][1]) < 0.5 and \
                abs(f["open"][0] - f["close"][0]) < 0.5, f
            assert f["open"][1] <= f["row"] + 0.5 and f["open"][1] < 1.6 * f["font"], f
        # A root is followed by the space its LaTeX writes (a thin space), not a word space;
        # `~` is a relation with room on both sides.
        spacing = page.evaluate(SPACING)
        assert len(spacing["roots"]) >= 3
        for r in spacing["roots"]:
            assert r["written"] - 0.06 <= r["gap"] <= r["written"] + 0.1, r
        assert len(spacing["sims"]) >= 2
        assert all(left >= 0.2 and right >= 0.2 for left, right in spacing["sims"]), spacing
        tag = "desktop" if width > 600 else "phone"
        shot(page, f"{tag}-top.png")
        core = page.locator("#code-core")
        core.scroll_into_view_if_needed()
        shot(core, f"{tag}-core.png")
        shot(page.locator(".pusht-panel"), f"{tag}-pusht.png")
        shot(page.locator("table.ring-seeds"), f"{tag}-ring-seeds.png")
        for i, name in ((0, "argmin"), (1, "forward"), (2, "loss"), (3, "posterior-mean")):
            display = page.locator("main .math").nth(i)
            display.scroll_into_view_if_needed()
            shot(display, f"{tag}-{name}.png")
        card = page.locator("#exercise-ex4")
        card.scroll_into_view_if_needed()
        shot(card, f"{tag}-ex4.png")
        colophon = page.locator("#colophon")
        # Region names in the colophon never break inside a word on a phone.
        for name in page.locator(".fingerprints td:first-child code").all():
            box = name.bounding_box()
            assert box["height"] < 2 * float(name.evaluate(
                "e => parseFloat(getComputedStyle(e).lineHeight) || 20")), name.inner_text()
        shot(colophon, f"{tag}-colophon.png")
    finally:
        context.close()


@pytest.mark.parametrize("js", [False, True], ids=["js-off", "js-on"])
def test_each_question_is_on_screen_before_any_outcome_and_folds_open_on_request(browser,
                                                                                 real_page, js):
    context, page, _ = open_page(browser, real_page, js=js, width=390)
    try:
        folds = page.locator("details.outcome")
        assert folds.count() >= 5
        first_fold = folds.first.bounding_box()["y"]
        for ex in ("ex1", "ex2"):
            card = page.locator(f"#exercise-{ex}")
            assert card.is_visible() and card.bounding_box()["y"] < first_fold
            assert card.locator("fieldset.predict input[type=radio]").count() == 3
        for i in range(folds.count()):
            fold = folds.nth(i)
            assert fold.get_attribute("open") is None
            body = fold.locator(".outcome-body")
            assert not body.is_visible()
            assert "states the outcome of" in fold.locator("summary").inner_text()
        fold = page.locator("details.outcome", has=page.locator(".ring-panel"))
        fold.locator("summary").first.click()
        assert page.locator(".ring-panel").is_visible()
        shot(page.locator("#exercise-ex1"), f"{'js' if js else 'nojs'}-phone-ex1.png")
    finally:
        context.close()


def test_a_prediction_reveals_the_run_only_after_it_is_committed(browser, tmp_path):
    root = make_project(tmp_path)
    (root / "graders/metadata/__init__.py").write_text(FAKE_METADATA)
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
