"""The chapter page on a scratch copy of the project: drift checks, bless, build, measure.

Each test copies the chapter, the reference file and the PushT inputs into tmp_path, blesses the
copy and re-stamps its figure provenance, so nothing here depends on the real file's current
hashes; the real prose and figure data are exercised as they are."""

from __future__ import annotations

import hashlib
import html.parser
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from site_render import __main__ as cli
from site_render.build import BuildError, build
from site_render.check import run_checks
from site_render.measure import MeasureError, measure
from site_render.project import (
    WallclockRow,
    config_hash,
    current_regions,
    figure_identity,
    load_chapter,
    read_wallclock,
    region_fingerprints,
    write_ledger,
    write_wallclock,
)
from tests import ROOT

REF = "reference/diffusion.py"


def restamp(root: Path) -> None:
    """Make the scratch copy consistent: bless it, point the figure provenance at its code and
    mark one wall-clock tier as measured with its config hash."""
    chapter = load_chapter(root)
    regions = current_regions(chapter)
    write_ledger(chapter, region_fingerprints(regions))
    for name in chapter.figure_names:
        path = chapter.path(chapter.figure_rel(name))
        data = json.loads(path.read_text())
        data["provenance"].update(figure_identity(chapter, name, regions))
        path.write_text(json.dumps(data))
    write_wallclock(chapter, [
        WallclockRow(0, "cpu-2core", "7.5", config_hash(chapter, regions), "abc1234", "2026-12-13",
                     "MEASURED"),
        WallclockRow(0, "cpu-laptop", "", "", "", "", "PENDING"),
    ])


def make_project(tmp_path: Path) -> Path:
    """A consistent scratch copy of everything the page is made from."""
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "chapter", root / "chapter")
    (root / "reference").mkdir()
    shutil.copy(ROOT / REF, root / REF)
    shutil.copy(ROOT / "reference" / "figures.py", root / "reference" / "figures.py")
    shutil.copytree(ROOT / "reference" / "pusht", root / "reference" / "pusht",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for folder in ("suggested", "promoted"):  # the exercises, read through their metadata
        if (ROOT / "exercises" / folder).is_dir():
            shutil.copytree(ROOT / "exercises" / folder, root / "exercises" / folder,
                            ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "graders" / "metadata", root / "graders" / "metadata",
                    ignore=shutil.ignore_patterns("__pycache__"))
    restamp(root)
    return root


@pytest.fixture
def project(tmp_path: Path) -> Path:
    return make_project(tmp_path)


def messages(root: Path) -> list[str]:
    return [str(p) for p in run_checks(root)]


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"fixture text {old!r} not in {path}"
    path.write_text(text.replace(old, new, 1))


def region_line(root: Path, name: str) -> int:
    chapter = load_chapter(root)
    return next(r.start for r in current_regions(chapter)[REF] if r.name == name)


def first_code_line(root: Path, name: str) -> str:
    chapter = load_chapter(root)
    region = next(r for r in current_regions(chapter)[REF] if r.name == name)
    return next(line for line in region.body.splitlines() if line.strip())


# ---------------------------------------------------------------- check
def test_a_consistent_copy_passes(project):
    assert messages(project) == []
    assert cli.main(["--root", str(project), "check"]) == 0


def test_an_edited_region_fails_with_region_hashes_and_what_to_do(project, capsys):
    before = {r.name: r.sha256 for r in current_regions(load_chapter(project))[REF]}
    line = first_code_line(project, "core")
    edit(project / REF, line + "\n", line + "  # an edit\n")
    after = {r.name: r.sha256 for r in current_regions(load_chapter(project))[REF]}
    found = messages(project)
    start = region_line(project, "core")
    ledger = [m for m in found if "region 'core' changed" in m]
    assert ledger == [
        f"{REF}:{start}: region 'core' changed: recorded sha256 {before['core']}, current "
        f"{after['core']}. Review the change (git diff {REF}), then run `python -m site_render "
        "bless`; regenerate the figures and re-measure the wall-clock rows that used it"]
    figures = [m for m in found if m.startswith("chapter/figures/")]
    assert len(figures) == 2 and all("re-run `python -m reference.figures`" in m and
                                     f"region {REF}#core" in m for m in figures)
    assert any(m.startswith("chapter/wallclock.csv:2: ") and "re-measure with `python -m "
               "site_render measure --tier cpu-2core`" in m for m in found)
    assert len(found) == 4, found
    assert cli.main(["--root", str(project), "check"]) == 1
    assert "4 problem(s)" in capsys.readouterr().err


def test_bless_fixes_the_ledger_but_not_the_figures_or_the_wall_clock(project):
    edit(project / REF, "TIME_DIM = 32", "TIME_DIM = 32  # same width")
    assert cli.main(["--root", str(project), "bless"]) == 0
    ledger = json.loads((project / "chapter/fingerprints.json").read_text())["files"][REF]
    assert ledger == {r.name: r.sha256 for r in current_regions(load_chapter(project))[REF]}
    found = messages(project)
    assert not any("changed: recorded" in m for m in found)
    assert sum("re-run `python -m reference.figures`" in m for m in found) == 2
    assert any("re-measure" in m for m in found)


def test_a_new_and_a_removed_region_are_reported(project):
    edit(project / REF, "# --- region: report ---", "# --- region: reports ---")
    edit(project / REF, "# --- endregion: report ---", "# --- endregion: reports ---")
    found = messages(project)
    assert any("region 'reports' is new" in m for m in found)
    assert any(m.startswith("chapter/fingerprints.json: region 'report' of reference/diffusion.py"
                            " is recorded but no longer in the file") for m in found)


def test_malformed_markers_are_reported_at_their_line(project):
    text = (project / REF).read_text()
    line = text.splitlines().index("# --- endregion: toy ---") + 1
    (project / REF).write_text(text.replace("# --- endregion: toy ---", "# --- endregion toy ---"))
    found = messages(project)
    assert found[0].startswith(f"{REF}:{line}: malformed region marker")
    # The layout error comes alone: no fingerprint noise, no include errors for that file.
    assert len(found) == 1, found


def test_unclosed_and_duplicate_regions_in_the_copy(project):
    text = (project / REF).read_text()
    (project / REF).write_text(text.replace("# --- endregion: data ---\n", ""))
    assert "region 'data' is never closed" in messages(project)[0] or \
        "starts inside region 'data'" in messages(project)[0]
    (project / REF).write_text(text + "# --- region: core ---\n# --- endregion: core ---\n")
    assert "duplicate region 'core'" in messages(project)[0]


def append_prose(root: Path, text: str) -> int:
    """Append a paragraph to the prose; returns the line number of its first line."""
    path = root / "chapter/chapter.md"
    body = path.read_text()
    path.write_text(body + "\n" + text + "\n")
    return body.count("\n") + 2


def test_an_include_that_does_not_resolve_names_file_and_line(project):
    line = append_prose(project, "{{#include reference/diffusion.py#nope}}")
    assert messages(project) == [
        f"chapter/chapter.md:{line}: include reference/diffusion.py#nope: reference/diffusion.py "
        "has no region 'nope' (its regions: setup, core, toy, data, train, eval, report)"]
    with pytest.raises(BuildError, match=f"chapter/chapter.md:{line}: include"):
        build(project, project / "out")


def test_an_include_of_an_untracked_file_is_refused(project):
    line = append_prose(project, "{{#include reference/pusht/env.py#env}}")
    (msg,) = messages(project)
    assert msg.startswith(f"chapter/chapter.md:{line}: include of reference/pusht/env.py: only "
                          "files listed in chapter.toml")


def test_a_directive_inside_a_paragraph_and_a_malformed_one(project):
    line = append_prose(project, "Some words\nand {{#include reference/diffusion.py#core}} here.")
    (msg,) = messages(project)
    assert msg.startswith(f"chapter/chapter.md:{line + 1}: ") and "line of its own" in msg
    path = project / "chapter/chapter.md"
    path.write_text(path.read_text().replace("and {{#include", "{{#include"))
    (msg,) = messages(project)
    assert msg.startswith(f"chapter/chapter.md:{line + 1}: malformed directive")
    path.write_text(path.read_text().replace("{{#include reference/diffusion.py#core}} here.",
                                             "{{#inclde reference/diffusion.py#core}}"))
    (msg,) = messages(project)
    assert msg.startswith(f"chapter/chapter.md:{line + 1}: malformed directive")


@pytest.mark.parametrize("typed", ["reached 25 % success", "covers 8/8 sectors",
                                   "a radius of 0.97", "takes 4 min", "in 3 s"])
def test_a_measured_number_typed_by_hand_fails(project, typed):
    line = append_prose(project, f"First line.\nThe run {typed}, as typed.")
    (msg,) = messages(project)
    assert msg.startswith(f"chapter/chapter.md:{line + 1}: ") and "typed by hand" in msg


def test_hand_typed_numbers_in_the_metadata_texts_fail_too(project):
    edit(project / "chapter/chapter.toml", "what learning to denoise changes about it.",
         "what learning to denoise changes about it, radius 0.06.")
    assert messages(project) == ["chapter/chapter.toml: objective 1: '0.06' looks like a "
                                 "measured number typed by hand; the page's measured numbers "
                                 "come from the figure data"]


def test_numbers_in_math_code_and_references_are_not_hand_typed(project):
    append_prose(project, "A constant $0.999$, code `--lr 3e-3 0.5`, chapter 1.5, and "
                 "{{ ring.across.blob.ring_hit | range_pct }} from the data.")
    assert messages(project) == []


def test_a_stale_or_mistyped_figure_reference_fails(project):
    line = append_prose(project, "Radius {{ ring.diffusion.steps_50.mean_radius | f2 }}.")
    (msg,) = messages(project)
    assert msg.startswith(f"chapter/chapter.md:{line}: ") and "not in the figure data" in msg
    assert "steps_10, steps_100, steps_2" in msg
    path = project / "chapter/chapter.md"
    path.write_text(path.read_text().replace("steps_50.mean_radius | f2", "steps_2 | f2"))
    assert "not a single value" in messages(project)[0]
    path.write_text(path.read_text().replace("steps_2 | f2", "steps_2.ring_hit | percent"))
    assert "unknown format 'percent'" in messages(project)[0]


def test_stale_missing_or_unprovenanced_figures(project):
    edit(project / "reference/pusht/env.py", "MAX_STEPS = 300", "MAX_STEPS = 300  # edit")
    found = messages(project)
    stale = [m for m in found if "reference/pusht/env.py: changed" in m]
    assert len(stale) == 1 and stale[0].startswith("chapter/figures/pusht.json: ")  # not the ring
    assert "re-run `python -m reference.figures`" in stale[0]
    assert any("re-measure" in m for m in found)  # the default run depends on the env too
    assert len(found) == 2, found
    restamp(project)
    edit(project / "reference/figures.py", "KEPT_POINTS = 300", "KEPT_POINTS = 300  # edit")
    assert sum("reference/figures.py: changed" in m for m in messages(project)) == 2
    restamp(project)
    (project / "reference/pusht/env.py").unlink()
    assert any("reference/pusht/env.py: deleted" in m for m in messages(project))
    restamp(project)
    ring = project / "chapter/figures/ring.json"
    data = json.loads(ring.read_text())
    del data["provenance"]["regions"]
    ring.write_text(json.dumps(data))
    assert messages(project) == ["chapter/figures/ring.json: provenance lacks regions: re-run "
                                 "`python -m reference.figures`"]
    ring.unlink()
    assert any(m == "chapter/figures/ring.json: missing: run `python -m reference.figures`"
               for m in messages(project))


def test_wall_clock_rows_are_checked(project):
    chapter = load_chapter(project)
    rows = read_wallclock(chapter)
    rows[0].config_hash = "0123456789abcdef"
    rows[1].minutes = "3.0"
    rows.append(WallclockRow(0, "tpu-pod", "1.0", rows[0].config_hash, "x", "2026-12-13",
                             "MEASURED"))
    rows.append(WallclockRow(0, "gpu-cuda", "", "", "", "", "MAYBE"))
    write_wallclock(chapter, rows)
    found = messages(project)
    assert any(m.startswith("chapter/wallclock.csv:2: tier 'cpu-2core' was measured with config "
                            "hash 0123456789abcdef") for m in found)
    assert any(m.startswith("chapter/wallclock.csv:3: a PENDING row carries no minutes")
               for m in found)
    assert any(m.startswith("chapter/wallclock.csv:4: unknown tier 'tpu-pod'") for m in found)
    assert any(m.startswith("chapter/wallclock.csv:5: status 'MAYBE'") for m in found)
    (project / "chapter/wallclock.csv").write_text("tier,minutes\ncpu-2core,3\n")
    assert messages(project)[0].startswith("chapter/wallclock.csv:1: header must be")


def test_broken_chapter_data_is_a_clear_message_not_a_traceback(project, capsys):
    (project / "chapter/fingerprints.json").write_text("{not json")
    assert any(m.startswith("chapter/fingerprints.json:1: not valid JSON")
               for m in messages(project))
    (project / "chapter/chapter.toml").write_text("[files\n")
    assert cli.main(["--root", str(project), "check"]) == 1
    assert "chapter/chapter.toml" in capsys.readouterr().err
    assert cli.main(["--root", str(project), "build", "--out", str(project / "o")]) == 1


# ---------------------------------------------------------------- build
class PageText(html.parser.HTMLParser):
    """Text inside elements with a given class, and every tag's attributes."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack, self.texts, self.tags = [], {}, []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs))
        if tag in ("br", "input", "meta", "circle", "path", "rect", "line", "use", "polyline",
                   "animateTransform", "animatetransform", "animate", "mspace"):
            return
        self.stack.append(attrs.get("class", ""))

    def handle_endtag(self, tag):
        if self.stack and tag not in ("br", "input", "meta"):
            self.stack.pop()

    def handle_data(self, data):
        for cls in set(self.stack):
            self.texts.setdefault(cls, []).append(data)

    def text(self, cls: str) -> str:
        return "".join(self.texts.get(cls, []))


def built(root: Path) -> tuple[str, Path]:
    result = build(root, root / "site")
    return result.path.read_text(), result.path


def test_the_page_is_self_contained_and_shows_every_fingerprint(project):
    page, path = built(project)
    regions = current_regions(load_chapter(project))[REF]
    for r in regions:  # colophon: all 64 hex digits
        assert f'<code class="fp-full">{r.sha256}</code>' in page
    for name in ("core", "toy", "data", "train", "eval"):  # SPEC: the Build section's panels
        r = next(x for x in regions if x.name == name)
        assert f'<span class="code-title">diffusion.py#{name}</span>' in page
        assert f'<code class="fp" title="{r.sha256}">{r.sha256[:10]}</code>' in page
    parser = PageText()
    parser.feed(page)
    for tag, attrs in parser.tags:  # nothing is fetched: no src, no stylesheet links
        assert "src" not in attrs, (tag, attrs)
        if tag in ("link", "use"):
            assert attrs.get("href", "#").startswith("#"), (tag, attrs)
    assert "<math" in page and "MathJax" not in page and "katex" not in page.lower()
    headings = re.findall(r'<h2 id="[^"]+">([^<]+)</h2>', page)
    assert headings[:9] == ["See it work", "The problem", "Build", "Run it", "What we cut",
                            "Break it", "Read the real thing", "Exercises", "What's next"]


def panel_code_text(page: str, region: str) -> str:
    """The code a panel holds, folded lines included, in page order (summaries left out)."""
    panel = re.search(rf'<figure class="code-panel" id="code-{region}".*?</figure>', page,
                      re.S).group(0)
    chunks = re.findall(r'<pre class="hl"><code>(.*?)</code></pre>', panel, re.S)
    parser = PageText()
    parser.feed("".join(f'<div class="probe">{c}</div>' for c in chunks))
    return parser.text("probe")


def test_code_panels_show_the_region_text_exactly(project):
    page, _ = built(project)
    chapter = load_chapter(project)
    for region in current_regions(chapter)[REF]:
        if f'id="code-{region.name}"' not in page:
            continue
        text = panel_code_text(page, region.name)
        assert text == region.body, region.name
        assert hashlib.sha256(text.encode()).hexdigest() == region.sha256


def test_answer_lines_are_folded_closed_and_named_but_still_in_the_panel(project):
    page, _ = built(project)
    core = next(r for r in current_regions(load_chapter(project))[REF] if r.name == "core")
    folds = re.findall(r'<details class="answer" data-exercise="(ex\d)"( open)?><summary>(.*?)'
                       r'</summary><pre class="hl"><code>(.*?)</code></pre></details>', page, re.S)
    assert [f[0] for f in folds] == ["ex3", "ex4"]
    for exercise, opened, summary, code in folds:
        assert not opened  # closed: the learner opens it
        assert f'href="#exercise-{exercise}"' in summary and "answer to" in summary
        parser = PageText()
        parser.feed(f'<div class="probe">{code}</div>')
        text = parser.text("probe")
        assert text in core.body
        name = {"ex3": "q_sample", "ex4": "posterior_mean"}[exercise]
        assert text.startswith(f"def {name}(") and f"def {name}(" in summary
    # Outside the folds, the page shows neither formula's code.
    unfolded = re.sub(r'<details class="answer".*?</details>', "", page, flags=re.S)
    assert "def q_sample" not in unfolded and "def posterior_mean" not in unfolded
    assert panel_code_text(page, "core") == core.body  # the include still covers it all


def test_an_answer_declaration_that_does_not_resolve_fails_the_check(project):
    edit(project / "chapter/chapter.toml", 'function = "q_sample"', 'function = "q_sampel"')
    (msg,) = messages(project)
    assert msg.startswith("chapter/chapter.toml: [[answers]] entry 1: no top-level def or class "
                          "'q_sampel' in reference/diffusion.py#core")
    with pytest.raises(BuildError, match="q_sampel"):
        build(project, project / "site")
    edit(project / "chapter/chapter.toml", 'function = "q_sampel"', 'function = "q_sample"')
    edit(project / "chapter/chapter.toml", 'exercise = "ex4"', 'exercise = "ex9"')
    (msg,) = messages(project)
    assert "exercise 'ex9' is not one of exercises/ (ex1, ex2, ex3, ex4)" in msg


def test_code_with_markup_characters_shows_literally(project):
    hostile = 'probe = "a < b && c > d </script><script>alert(1)</script> &amp;"\n'
    line = first_code_line(project, "core")
    edit(project / REF, line + "\n", line + "\n" + hostile)
    restamp(project)
    page, _ = built(project)
    assert page.count("<script>") == 2  # ours: the class switch in <head>, the enhancer
    assert "alert(1)</script>" not in page
    parser = PageText()
    parser.feed(page)
    assert hostile.strip() in parser.text("hl")


def test_every_measured_number_in_the_prose_comes_from_the_figure_data(project):
    ring = project / "chapter/figures/ring.json"
    data = json.loads(ring.read_text())
    data["across"]["diffusion"]["steps_100"]["ring_hit"] = [0.123, 0.456]
    data["regression"]["mean_radius"] = 0.0789
    ring.write_text(json.dumps(data))
    page, _ = built(project)
    assert page.count('<span class="fig" data-source="ring.across.diffusion.steps_100.ring_hit">'
                      "12\u201346\u00a0%</span>") >= 3
    assert '<span class="fig" data-source="ring.regression.mean_radius">0.08</span>' in page
    main = page.split('<footer id="colophon"')[0]
    assert "blessed" not in main


def test_build_never_blesses_and_shows_drift_in_a_banner(project):
    ledger = (project / "chapter/fingerprints.json").read_bytes()
    page, _ = built(project)
    assert '<aside class="drift-banner"' not in page
    edit(project / REF, "TIME_DIM = 32", "TIME_DIM = 32  # drift")
    page, _ = built(project)
    assert (project / "chapter/fingerprints.json").read_bytes() == ledger
    assert '<aside class="drift-banner"' in page and "region &#39;core&#39; changed" in page
    assert '<b class="pending">differs</b>' in page
    assert run_checks(project)  # still failing: the build did not paper over it


def test_wall_clock_learner_table_and_the_colophon_ledger(project):
    page, _ = built(project)
    main, colophon = page.split('<footer id="colophon"', 1)
    learner = re.search(r'<table class="wallclock">(.*?)</table>', main, re.S).group(1)
    assert re.findall(r'data-tier="([^"]+)"', learner) == ["cpu-2core"]  # measured tiers only
    assert "~7.5 min" in learner
    for developer in ("PENDING", "MEASURED", "abc1234", "not yet measured", "measure --tier"):
        assert developer not in main, developer
    row = re.search(r'<tr data-tier="cpu-2core">(.*?)</tr>', colophon, re.S).group(1)
    assert "~7.5 min (measured)" in row and "MEASURED" in row and "abc1234" in row
    for tier in ("cpu-laptop", "gpu-cuda"):  # a PENDING row, and a tier with no row at all
        row = re.search(rf'<tr data-tier="{tier}">(.*?)</tr>', colophon, re.S).group(1)
        assert "not yet measured" in row and "PENDING" in row
        assert f"measure --tier {tier}" in row
    chapter = load_chapter(project)
    write_wallclock(chapter, [WallclockRow(0, "cpu-2core", "", "", "", "", "PENDING")])
    page, _ = built(project)
    assert "has not been timed on any kind of machine yet" in page.split('id="colophon"')[0]


def test_the_ring_and_pusht_panels_carry_real_samples_and_rollouts(project):
    page, _ = built(project)
    ring = json.loads((project / "chapter/figures/ring.json").read_text())
    for steps in (2, 10, 100):
        group = re.search(rf'<g class="cloud diffusion" data-steps="{steps}">(.*?)</g>',
                          page).group(1)
        assert group.count("<circle") == len(ring["diffusion"][f"steps_{steps}"]["points"]) == 300
    for cloud in ("target", "regression"):
        group = re.search(rf'<g id="ring-{cloud}-pts"[^>]*>(.*?)</g>', page).group(1)
        assert group.count("<circle") == 300
        assert page.count(f'<use href="#ring-{cloud}-pts"/>') == 3
    assert page.count('viewBox="0 0 460 460"') == 3
    pusht = json.loads((project / "chapter/figures/pusht.json").read_text())
    assert page.count('<svg class="pusht"') == 3
    starts = set()
    for key in ("steps_2", "steps_10", "steps_100"):
        frames = len(pusht["policies"][key]["rollout"]["block"])
        values = re.search(rf'data-policy="{key}".*?type="translate" dur="[^"]+" '
                           r'repeatCount="indefinite" values="([^"]+)"', page, re.S).group(1)
        assert len(values.split(";")) >= frames
        starts.add(values.split(";")[0])
    assert len(starts) == 1  # the same held-out start for every step count


@pytest.mark.parametrize("panel", ["ring", "pusht"])
def test_the_steps_controls_are_radio_buttons_that_need_no_script(project, panel):
    page, _ = built(project)
    radios = re.findall(rf'<input type="radio" class="steps-radio" name="{panel}-steps" '
                        rf'id="{panel}-steps-(\d+)" value="\d+"( checked)?>', page)
    assert [k for k, _ in radios] == ["2", "10", "100"]
    assert [k for k, c in radios if c] == ["100"]  # the full budget shows first
    views = re.search(rf'<div class="views {panel}-views">(.*)', page, re.S).group(1)
    assert re.findall(r'class="(?:ring|pusht)-view view" data-steps="(\d+)"', views)[:3] == \
        ["2", "10", "100"]
    for k in ("2", "10", "100"):
        assert f'<label for="{panel}-steps-{k}">{k}</label>' in page


def test_results_table_per_seed_and_pooled_from_the_figure_data(project):
    pusht_file = project / "chapter/figures/pusht.json"
    data = json.loads(pusht_file.read_text())
    page, _ = built(project)
    table = re.search(r'<table class="seeds results">(.*?)</table>', page, re.S).group(1)
    rows = re.findall(r'<tr (?:class="pooled" )?data-seed="([^"]+)">(.*?)</tr>', table, re.S)
    assert [seed for seed, _ in rows] == [*data["seeds"], "pooled"]
    for seed, cells in rows:
        run = data["pooled"] if seed == "pooled" else data["seeds"][seed]
        for key in ("untrained", "steps_100"):
            lo, hi = run[key]["success_ci95"]
            assert f'{run[key]["successes"]}/{run[key]["episodes"]}' in cells
            assert f"({lo * 100:.0f}\u2013{hi * 100:.0f}\u00a0%)" in cells
            assert f'{run[key]["mean_return"]:.1f}' in cells
    ring = re.search(r'<table class="seeds ring-seeds">(.*?)</table>', page, re.S).group(1)
    assert re.findall(r'<tr data-seed="([^"]+)">', ring) == list(data["seeds"])


FAKE_METADATA = '''
"""A stand-in for graders/metadata/: the shape site_render reads."""
import dataclasses
from pathlib import Path

@dataclasses.dataclass
class Found:
    id: str
    kind: str
    status: str
    path: Path
    meta: dict
    draft: dict = None

def find_exercises(root):
    root = Path(root)
    return [
        Found("ex3", "bughunt", "promoted", root / "exercises/promoted/ex3.py",
              {"title": "Bug <hunt>", "prompt": "Fix $\\\\sqrt{1 - \\\\bar\\\\alpha}$ & more.",
               "hint": "Look at *one* coefficient.", "points": 2,
               "effort": {"reading_minutes": 12, "runs": 3}}),
        Found("ex4", "completion", "suggested", root / "exercises/suggested/ex4.py",
              {"title": "Complete", "prompt": "Write it.", "hint": "", "points": 3}),
        Found("ex1", "predict", "suggested", root / "exercises/suggested/ex1.py",
              {"title": "Predict", "prompt": "Which?", "hint": "", "points": 1,
               "choices": {"A": "same", "B": "diffusion <wins>", "C": "regression"},
               "effort": {"reading_minutes": 5, "runs": 1},
               "answer_salt": "s4lt", "answer_sha256": "DEADBEEF" * 8}),
    ]
'''


def test_exercises_render_from_metadata_with_status_and_a_closed_reveal(project):
    (project / "graders/metadata/__init__.py").write_text(FAKE_METADATA)
    page, _ = built(project)
    ex1 = page.index('id="exercise-ex1"')
    ex3 = page.index('id="exercise-ex3"')
    assert ex1 < ex3  # the ids' order (ex1, ex2, ...), not the order they were found in
    main, colophon = page.split('<footer id="colophon"', 1)
    assert "candidate" not in main.split('id="exercise-ex1"')[1]  # review state: colophon only
    assert "<code>ex1</code> Predict: candidate (suggested, not yet reviewed)" in colophon
    assert "<code>ex3</code> Bug &lt;hunt&gt;: official (promoted)" in colophon
    assert "Bug &lt;hunt&gt;" in page and "diffusion &lt;wins&gt;" in page
    assert "<math" in page[ex3:]
    # The reveal sits closed, holds the commands, and no answer key of any kind.
    reveal = re.search(r'<details class="reveal" data-exercise="ex1">(.*?)</details>', page, re.S)
    assert reveal and "<details class=\"reveal\" data-exercise=\"ex1\" open" not in page
    assert "python -m graders predict ex1" in reveal.group(1)
    assert "python -m graders check ex1" in reveal.group(1)
    assert "DEADBEEF" not in page and "s4lt" not in page
    assert page.count('name="predict-ex1"') == 3


def test_no_exercises_and_a_broken_reader_still_build(project):
    shutil.rmtree(project / "exercises")  # a chapter before its exercises: no answer folds yet
    toml = project / "chapter/chapter.toml"
    toml.write_text(re.sub(r"\[\[answers\]\]\n(.+\n)+", "", toml.read_text()))
    page, _ = built(project)
    assert "No exercise files yet" in page
    (project / "graders/metadata/__init__.py").write_text(
        "def find_exercises(root):\n    raise OSError('x')\n")
    result = build(project, project / "site")
    assert any("could not be read (OSError: x)" in w for w in result.warnings)
    assert "could not be read (OSError: x)" in result.path.read_text()


def test_figure_data_of_the_wrong_shape_is_a_clear_build_error(project):
    ring = project / "chapter/figures/ring.json"
    data = json.loads(ring.read_text())
    del data["diffusion"]["steps_10"]
    ring.write_text(json.dumps(data))
    with pytest.raises(BuildError, match=r"chapter/figures/ring.json: not the shape the ring panel "
                       r"reads \(KeyError: 'steps_10'\): re-run `python -m reference.figures`"):
        build(project, project / "site")


def test_build_and_check_import_neither_torch_nor_the_program(project):
    code = textwrap.dedent(f"""
        import sys
        from site_render.__main__ import main
        assert main(["--root", {str(project)!r}, "build", "--out", {str(project / "o")!r}]) == 0
        assert main(["--root", {str(project)!r}, "check"]) == 0
        # and the real tree, whose exercises come through graders/metadata/
        assert main(["build", "--out", {str(project / "real")!r}]) == 0
        assert "exercise-ex1" in open({str(project / "real" / "index.html")!r}).read()
        # reference/atomic.py, the stdlib-only writer, is the one piece of reference/ it uses
        bad = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "numpy", "graders")
                     or (m.startswith("reference") and m not in ("reference", "reference.atomic")))
        assert not bad, bad
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr


def test_the_build_is_deterministic(project):
    first, _ = built(project)
    second, _ = built(project)
    assert first == second


# ---------------------------------------------------------------- measure
def fake_run(project: Path, body: str) -> list[str]:
    script = project / "fake_run.py"
    script.write_text(textwrap.dedent(body))
    return [str(script)]


def test_measure_records_a_row_the_check_accepts(project):
    command = fake_run(project, """
        import json, sys, pathlib
        out = pathlib.Path(sys.argv[sys.argv.index("--out") + 1])
        (out / "metrics.json").write_text(json.dumps({"success_rate": 0.5}))
    """)
    chapter = load_chapter(project)
    row = measure(chapter, "gpu-cuda", command=command)
    rows = read_wallclock(chapter)
    assert [r.tier for r in rows] == ["cpu-2core", "cpu-laptop", "gpu-cuda"]
    assert rows[-1].status == "MEASURED" and rows[-1].config_hash == config_hash(chapter)
    assert float(rows[-1].minutes) > 0 and row.date == rows[-1].date
    assert messages(project) == []
    measure(chapter, "cpu-laptop", command=command)  # replaces that tier's PENDING row in place
    assert [r.tier for r in read_wallclock(chapter)] == ["cpu-2core", "cpu-laptop", "gpu-cuda"]
    assert read_wallclock(chapter)[1].status == "MEASURED"


def test_a_failed_run_records_nothing(project):
    chapter = load_chapter(project)
    before = (project / "chapter/wallclock.csv").read_bytes()
    with pytest.raises(MeasureError, match="exit 3"):
        measure(chapter, "cpu-laptop", command=fake_run(project, "raise SystemExit(3)"))
    with pytest.raises(MeasureError, match="no readable metrics.json"):
        measure(chapter, "cpu-laptop", command=fake_run(project, "print('nothing')"))
    with pytest.raises(MeasureError, match="unknown tier 'tpu'"):
        measure(chapter, "tpu", command=[])
    assert (project / "chapter/wallclock.csv").read_bytes() == before


def git(root: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True,
                          env={**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@x",
                               "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@x"}).stdout


@pytest.mark.training
def test_measure_refuses_a_dirty_tree_or_records_what_was_dirty(project):
    command = fake_run(project, """
        import json, sys, pathlib
        out = pathlib.Path(sys.argv[sys.argv.index("--out") + 1])
        (out / "metrics.json").write_text(json.dumps({"success_rate": 0.5}))
    """)
    git(project, "init", "-q")
    git(project, "add", "-A")
    git(project, "commit", "-qm", "scratch")
    head = git(project, "rev-parse", "--short=10", "HEAD").strip()
    chapter = load_chapter(project)
    assert measure(chapter, "cpu-laptop", command=command).commit == head  # clean: recorded
    edit(project / "reference/pusht/env.py", "MAX_STEPS = 300", "MAX_STEPS = 300  # local edit")
    before = (project / "chapter/wallclock.csv").read_bytes()
    with pytest.raises(MeasureError, match=rf"differ from commit {head}: reference/pusht/env.py"):
        measure(chapter, "cpu-laptop", command=command)
    assert (project / "chapter/wallclock.csv").read_bytes() == before
    row = measure(chapter, "cpu-laptop", command=command, allow_dirty=True)
    assert row.commit == f"{head}+dirty:reference/pusht/env.py"
    assert read_wallclock(chapter)[1].commit == row.commit


def test_a_row_measured_dirty_without_naming_what_fails_the_check(project):
    chapter = load_chapter(project)
    rows = read_wallclock(chapter)
    rows[0].commit = "4ddd779a91+dirty"
    write_wallclock(chapter, rows)
    (msg,) = messages(project)
    assert msg.startswith("chapter/wallclock.csv:2: tier 'cpu-2core' was measured on a tree with "
                          "uncommitted changes that the row does not name")


def test_each_exercise_shows_an_estimate_from_reading_plus_measured_check_time(project):
    (project / "graders/metadata/__init__.py").write_text(FAKE_METADATA)
    (project / "chapter/checktime.csv").unlink(missing_ok=True)
    page, _ = built(project)
    assert 'class="ex-time"' not in page  # no measured check time: no estimate
    chapter = load_chapter(project)
    from site_render.project import write_checktimes
    write_checktimes(chapter, [
        {"exercise": "ex1", "check_seconds": "9.0", "commit": "abc", "date": "2026-12-14"},
        {"exercise": "ex3", "check_seconds": "50.0", "commit": "abc", "date": "2026-12-14"}])
    page, _ = built(project)
    ex1 = 5 + 1  # EXERCISE["effort"] above: 5 minutes, plus 9 s rounded up to a whole minute
    ex3 = 12 + -(-3 * 50 // 60)
    assert re.search(rf'id="exercise-ex1".*?<span class="ex-time" title="[^"]*9.0 s each '
                     rf'\(measured\)">about {ex1} min</span>', page, re.S)
    assert re.search(rf'id="exercise-ex3".*?about {ex3} min</span>', page, re.S)
    (project / "chapter/checktime.csv").write_text("exercise,seconds\nex1,3\n")
    assert any(m.startswith("chapter/checktime.csv:1: header must be") for m in messages(project))


class _Unfolded(html.parser.HTMLParser):
    """The page's text with every outcome fold left out (what a reader sees before opening
    one), and the attributes of each fold."""

    def __init__(self):
        super().__init__()
        self.text, self.folds, self.depth, self.in_summary = [], [], 0, False
        self.sources: list[str] = []  # figure values shown outside every fold

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "details" and (self.depth or "outcome" in (attrs.get("class") or "")):
            if not self.depth:
                self.folds.append(attrs)
            self.depth += 1
        elif tag == "summary" and self.depth == 1:
            self.in_summary = True
        elif not self.depth and attrs.get("data-source"):
            self.sources.append(attrs["data-source"])

    def handle_endtag(self, tag):
        if tag == "details" and self.depth:
            self.depth -= 1
        elif tag == "summary":
            self.in_summary = False

    def handle_data(self, data):
        if not self.depth or self.in_summary:
            self.text.append(data)


def test_predictions_are_asked_first_and_every_outcome_is_folded_closed(project):
    page, _ = built(project)
    main = page.split('<footer id="colophon"', 1)[0]
    # The questions: both predict-then-run cards, with their choices, before the first fold.
    asked = main.index('<div class="exercises predictions">')
    first_fold = main.index('<details class="outcome"')
    assert asked < main.index('id="exercise-ex1"') < main.index('id="exercise-ex2"') < first_fold
    assert main[asked:first_fold].count('<fieldset class="predict"') == 2
    assert main.count('id="exercise-ex1"') == main.count('id="exercise-ex2"') == 1
    pointers = main[main.index('<div class="exercises exercises">'):]
    assert 'href="#exercise-ex1"' in pointers and 'href="#exercise-ex2"' in pointers
    # Each panel that shows an outcome sits inside a closed fold; no fold starts open.
    parser = _Unfolded()
    parser.feed(main)
    assert parser.folds and all("open" not in f for f in parser.folds)
    assert {f["data-exercises"] for f in parser.folds} >= {"ex1", "ex2", "ex1 ex2"}
    visible = " ".join(parser.text)
    for hidden in ('class="panel ring-panel"', 'class="seeds ring-seeds"'):
        at = main.index(hidden)
        assert main[:at].count('<details class="outcome"') == \
            main[:at].count("</div></details>") + 1, hidden
    # The numbers the testers read before predicting are not on screen any more.
    ring = json.loads((project / "chapter/figures/ring.json").read_text())
    from site_render.prose import format_value
    steps_2 = format_value(ring["across"]["diffusion"]["steps_2"]["ring_hit"], "range_pct")
    assert steps_2 in main and steps_2 not in visible
    assert 'data-source="ring.regression.mean_radius"' in main
    from site_render.outcomes import declared
    from site_render.project import load_chapter
    entries, problems = declared(load_chapter(project).meta)
    assert len(entries) == 2 and not problems
    shown = [src for src in parser.sources if any(e.matches(src) for e in entries)]
    assert parser.sources and shown == []
    assert "Two jumps from pure noise" in main and "Two jumps from pure noise" not in visible
    assert "states the outcome of" in visible  # each summary says what it holds
    callout = main[main.index("<blockquote>"):main.index("</blockquote>")]
    assert "Predict first" in callout and "come back" not in callout


def test_the_predict_choices_are_balanced_and_their_answers_differ():
    """No choice gives itself away by its form: each states an outcome and a reason, of
    similar length, and the two exercises' answers are different letters."""
    from graders.metadata import find_exercises
    from graders.predict.keys import is_intended
    predicts = [e for e in find_exercises(ROOT) if e.kind == "predict"]
    assert [e.id for e in predicts][:2] == ["ex1", "ex2"]
    answers = []
    for ex in predicts[:2]:
        texts = ex.choices
        assert all(", because " in t for t in texts.values()), texts
        lengths = [len(t) for t in texts.values()]
        assert max(lengths) <= 1.2 * min(lengths), (ex.id, lengths)
        (answer,) = [c for c in texts if is_intended(ex.meta, c)]
        others = [len(t) for c, t in texts.items() if c != answer]
        assert len(texts[answer]) <= 1.1 * max(others), (ex.id, answer, lengths)
        answers.append(answer)
    assert answers[0] != answers[1], answers


def test_a_fold_renders_as_a_closed_details_naming_its_exercises():
    from site_render.build import outcome_fold
    opening = outcome_fold("ex1, ex2", "The <ring>")
    assert opening.startswith('<details class="outcome" data-exercises="ex1 ex2"><summary>')
    assert not re.match(r"<details[^>]* open", opening) and "The &lt;ring&gt;" in opening
    assert '<a href="#exercise-ex1">ex1</a> and <a href="#exercise-ex2">ex2</a>' in opening
    assert "your predictions" in opening and "your prediction:" not in opening


def test_a_real_math_font_is_embedded_and_covers_the_page_math(project):
    import base64
    import io

    from fontTools.ttLib import TTFont
    page, _ = built(project)
    data = re.search(r'@font-face \{ font-family: "Chapter Math";.*?src: url\(data:font/woff;'
                     r'base64,([A-Za-z0-9+/=]+)\) format\("woff"\)', page).group(1)
    font = TTFont(io.BytesIO(base64.b64decode(data)))
    assert "MATH" in font  # an OpenType math font: stretchy fences, radicals, accents
    assert "STIX Two Math" in font["name"].getDebugName(1)
    cmap = font.getBestCmap()
    for mathml in re.findall(r"<math\b.*?</math>", page, re.S):
        for text in re.findall(r">([^<]+)<", mathml):
            for char in html.unescape(text).strip():
                assert ord(char) in cmap or char.isspace(), (char, mathml[:80])
    assert len(data) < 200_000  # a subset, not the whole 1.5 MB font


def test_accents_become_centred_math_accents():
    import latex2mathml.converter

    from site_render.mathml import tidy_mathml
    hat = tidy_mathml(latex2mathml.converter.convert(r"\hat x_0"))
    assert '<mover accent="true"><mi>x</mi><mo>&#x002C6;</mo></mover>' in hat
    bar = tidy_mathml(latex2mathml.converter.convert(r"\bar\alpha_t"))
    assert '<mover accent="true"><mi>&#x003B1;</mi><mo stretchy="true">&#x000AF;</mo>' in bar
    tilde = tidy_mathml(latex2mathml.converter.convert(r"\tilde\sigma"))
    assert "&#x002DC;" in tilde and "&#x0007E;" not in tilde


def test_norms_become_one_fenced_row_with_matching_bars():
    from site_render.mathml import to_mathml
    norm = to_mathml(r"\mathbb{E}\left[ \lVert y - c \rVert^2 \right]")
    bar = '<mo stretchy="false" fence="true" form="{}">&#x02016;</mo>'
    assert (f'<msup><mrow>{bar.format("prefix")}<mi>y</mi><mo>&#x02212;</mo><mi>c</mi>'
            f'{bar.format("postfix")}</mrow><mn>2</mn></msup>') in norm
    grown = to_mathml(r"\left\lVert \frac{a}{b} \right\rVert")  # asked to grow: it may
    assert grown.count('stretchy="true" fence="true"') == 2
    # Bars sized by the author, or whose partner sits in another group, stay as written.
    from site_render.mathml import fence_norms
    assert fence_norms(r"\bigl\lVert x \bigr\rVert") == r"\bigl\lVert x \bigr\rVert"
    assert fence_norms(r"{\lVert y} \rVert") == r"{\lVert y} \rVert"
    assert fence_norms(r"\lVert a \lVert b \rVert c \rVert").count(r"\left\lVert") == 2


def test_sim_is_a_relation_and_the_page_has_no_loose_norm_bars(project):
    from site_render.mathml import to_mathml
    assert "<mi>&#x003F5;</mi><mo>&#x0223C;</mo><mi>&#x1D4A9;</mi>" in to_mathml(
        r"\epsilon \sim \mathcal{N}")
    page, _ = built(project)
    assert "<mi>&#x0007E;</mi>" not in page and page.count("&#x0223C;") >= 2
    assert "<mo>&#x02016;</mo>" not in page
    assert page.count('fence="true" form="prefix">&#x02016;') == \
        page.count('fence="true" form="postfix">&#x02016;') >= 2


def test_display_math_scrolls_in_its_box_rather_than_shrinking(project):
    page, _ = built(project)
    boxes = re.findall(r'<div class="math"([^>]*)>', page)
    assert len(boxes) >= 4 and set(boxes) == {""}  # no per-equation width or style
    css = (ROOT / "site_render/templates/page.css").read_text()
    assert re.search(r"\.math \{[^}]*overflow-x: auto", css)
    assert "cqi" not in css and "--ems" not in css and "--fit" not in css
