"""graders.metadata: discovery and metadata read without running the files, stdlib only."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from graders.metadata import ROOT, ExerciseNotFound, MetadataError, find_exercises, get_exercise
from graders.metadata.files import code_fingerprint, read_literal, read_literals, set_literal

GOOD = textwrap.dedent('''\
    """A test exercise."""
    import os

    EXERCISE = {
        "id": "ex3",
        "title": "A title",
        "kind": "bughunt",
        "points": 2,
        "function": "forward_noise",
        "grader": "graders.properties.forward_noise",
        "prompt": "Do *this*.",
        "hint": "Think.",
    }

    PROMOTION = None

    os.environ["Z2R_METADATA_TEST_RAN"] = "1"  # must never run while reading


    def forward_noise(x0, noise, acp):
        return x0
    ''')


def make_root(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = tmp_path / "exercises" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return tmp_path


def test_the_repository_exercises_are_found_in_order_with_valid_metadata():
    exercises = find_exercises(ROOT)
    ids = [e.id for e in exercises]
    assert ids == sorted(ids, key=lambda i: int(i[2:]))
    assert {"ex3", "ex4"} <= set(ids)
    by_id = {e.id: e for e in exercises}
    assert by_id["ex3"].kind == "bughunt" and by_id["ex3"].function == "forward_noise"
    assert by_id["ex4"].kind == "completion"
    assert by_id["ex4"].function == "reverse_posterior_mean"
    for exercise in exercises:
        assert exercise.title and exercise.prompt and exercise.points > 0
        assert exercise.status in ("suggested", "promoted")
        assert exercise.promotion is None or isinstance(exercise.promotion, dict)
    assert by_id["ex3"].reflection["variable"] == "WHY_LOSS_FALLS"


def test_reading_metadata_never_runs_the_file(tmp_path, monkeypatch):
    monkeypatch.delenv("Z2R_METADATA_TEST_RAN", raising=False)
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": GOOD})
    [exercise] = find_exercises(root)
    assert exercise.meta["prompt"] == "Do *this*."
    import os
    assert "Z2R_METADATA_TEST_RAN" not in os.environ


def test_metadata_package_is_pure_stdlib_and_loads_from_its_folder():
    # The page renderer loads graders/metadata/ by path, without graders/__init__ or torch.
    code = textwrap.dedent(f"""
        import importlib.util, sys
        folder = {str(ROOT / "graders/metadata")!r}
        spec = importlib.util.spec_from_file_location("m", folder + "/__init__.py",
                                                      submodule_search_locations=[folder])
        m = importlib.util.module_from_spec(spec); sys.modules["m"] = m
        spec.loader.exec_module(m)
        found = m.find_exercises({str(ROOT)!r})
        assert found and "torch" not in sys.modules and "hypothesis" not in sys.modules
        assert not any(name.split(".")[0] == "graders" for name in sys.modules)
        print(",".join(e.id for e in found))
        """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd="/", check=True).stdout
    assert "ex3" in out and "ex4" in out


def test_an_id_in_both_folders_is_an_error_naming_both(tmp_path):
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": GOOD,
                                "promoted/ex3_bughunt_x.py": GOOD})
    with pytest.raises(MetadataError) as err:
        find_exercises(root)
    assert "suggested/ex3_bughunt_x.py" in str(err.value)
    assert "promoted/ex3_bughunt_x.py" in str(err.value)


def test_a_promoted_exercise_is_found_there(tmp_path):
    root = make_root(tmp_path, {"promoted/ex3_bughunt_x.py": GOOD})
    exercise = get_exercise("ex3", root)
    assert exercise.status == "promoted"
    assert exercise.relpath(root) == "exercises/promoted/ex3_bughunt_x.py"


def test_unknown_ids_list_the_valid_ones_and_short_forms_work(tmp_path):
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": GOOD})
    with pytest.raises(ExerciseNotFound, match="valid ids: ex3"):
        get_exercise("ex9", root)
    assert get_exercise("3", root).id == "ex3"
    assert get_exercise("EX3", root).id == "ex3"


def test_a_syntax_error_in_the_learners_code_does_not_hide_the_metadata(tmp_path):
    broken = GOOD.replace("return x0", "return (x0")
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": broken})
    with pytest.raises(SyntaxError):
        ast.parse(broken)
    [exercise] = find_exercises(root)
    assert exercise.title == "A title" and exercise.promotion is None


@pytest.mark.parametrize("change, message", [
    (('"kind": "bughunt"', '"kind": "quiz"'), "'kind' must be one of"),
    (('"points": 2', '"points": 0'), "'points' must be a positive number"),
    (('"id": "ex3"', '"id": "ex4"'), "the file name says 'ex3'"),
    (('"function": "forward_noise",', ''), "needs 'function'"),
    (('"grader": "graders.properties.forward_noise",', ''), "needs 'grader'"),
    (('"points": 2', '"points": 2, "effort": {"runs": -1}'), "'effort' must be"),
    (('"title": "A title",', ''), "missing 'title'"),
    (('"points": 2', '"points": len("ab")'), "must be a plain literal"),
    (('"points": 2', '"points": 2, "stub": "abc"'), "'stub' is for a bughunt exercise"),
    (('"kind": "bughunt"', '"kind": "completion", "stub": "' + "0" * 64 + '"'),
     "'stub' is for a bughunt exercise"),
    (('"points": 2', '"points": 2, "hnit": "x"'), "unknown key 'hnit' \\(did you mean 'hint'"),
    (('"points": 2', '"points": 2, "time_limt_s": 1'), "did you mean 'time_limit_s'"),
    (('"points": 2', '"points": 2, "time_limit_s": 0'), "'time_limit_s' must be a number"),
    (('"points": 2', '"points": 2, "check_budget_s": "5"'), "'check_budget_s' must be"),
    (('"points": 2', '"points": 2, "version": 1.5'), "'version' must be a whole number"),
])
def test_malformed_metadata_is_rejected_with_the_file_and_what_to_fix(tmp_path, change, message):
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": GOOD.replace(*change)})
    with pytest.raises(MetadataError, match=message) as err:
        find_exercises(root)
    assert "ex3_bughunt_x.py" in str(err.value)


def test_a_file_without_metadata_is_rejected(tmp_path):
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": "def forward_noise(): pass\n"})
    with pytest.raises(MetadataError, match="no top-level EXERCISE"):
        find_exercises(root)


def test_predict_metadata_needs_choices(tmp_path):
    text = GOOD.replace('"kind": "bughunt"', '"kind": "predict"')
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": text})
    with pytest.raises(MetadataError, match="needs 'choices'"):
        find_exercises(root)
    text = text.replace('"hint": "Think.",', '"hint": "Think.", "choices": {"A": "a", "B": "b"},')
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": text})
    assert find_exercises(root)[0].choices == {"A": "a", "B": "b"}


def test_set_literal_rewrites_only_that_assignment_atomically(tmp_path):
    path = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": GOOD}) / \
        "exercises/suggested/ex3_bughunt_x.py"
    record = {"promoted_at": "2026-01-01T00:00:00Z", "evidence": ["stub fails", "a" * 120]}
    set_literal(path, "PROMOTION", record)
    assert read_literal(path, "PROMOTION") == record
    before, after = GOOD.splitlines(), path.read_text().splitlines()
    assert after[:before.index("PROMOTION = None")] == before[:before.index("PROMOTION = None")]
    assert after[-2:] == before[-2:]
    set_literal(path, "PROMOTION", None)
    assert path.read_text() == GOOD
    set_literal(path, "NEW_NAME", [1, 2])
    assert read_literals(path, ["NEW_NAME"])["NEW_NAME"][0] == [1, 2]
    assert sorted(p.name for p in path.parent.iterdir()) == ["ex3_bughunt_x.py"]


def test_a_generator_draft_is_read_and_a_malformed_one_named(tmp_path):
    draft = ('DRAFT = {"generator": "draft 1", "kind": "bughunt",\n'
             '         "mutation": {"operator": "drop_sqrt"}, "measurements": {"ring_hit": 0.4}}\n')
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": GOOD + draft})
    (exercise,) = find_exercises(root)
    assert exercise.draft["mutation"] == {"operator": "drop_sqrt"}
    broken = draft.replace('"mutation"', '"knob"')   # a bughunt draft must say its mutation
    root = make_root(tmp_path / "b", {"suggested/ex3_bughunt_x.py": GOOD + broken})
    with pytest.raises(MetadataError, match="DRAFT.*'mutation'"):
        find_exercises(root)
    assert find_exercises(make_root(tmp_path / "c", {"suggested/ex3_bughunt_x.py": GOOD})
                          )[0].draft is None


def test_a_draft_record_beside_the_exercise_is_its_draft_and_a_stale_one_is_not(tmp_path):
    """The generator keeps a draft's record in exercises/drafts/ID.json, not in the file:
    read back as the exercise's draft when it names that file; one left by another file of
    the same id (a deleted draft) describes nothing; a malformed one is named."""
    import json
    root = make_root(tmp_path, {"suggested/ex3_bughunt_x.py": GOOD})
    record = {"exercise": "ex3", "file": "ex3_bughunt_x.py", "generator": "draft 1",
              "kind": "bughunt", "mutation": {"operator": "drop_sqrt"},
              "measurements": {"ring_hit": 0.4}}
    drafts = root / "exercises" / "drafts"
    drafts.mkdir()
    (drafts / "ex3.json").write_text(json.dumps(record))
    (exercise,) = find_exercises(root)
    assert exercise.draft["mutation"] == {"operator": "drop_sqrt"}
    assert "DRAFT" not in read_literals(exercise.path, ["DRAFT"])
    (drafts / "ex3.json").write_text(json.dumps({**record, "file": "ex3_bughunt_old.py"}))
    assert find_exercises(root)[0].draft is None
    (drafts / "ex3.json").write_text(json.dumps({**record, "measurements": {}}))
    with pytest.raises(MetadataError, match="ex3.json.*'measurements' must be a non-empty"):
        find_exercises(root)
    (drafts / "ex3.json").write_text("{not json")
    with pytest.raises(MetadataError, match="record of ex3 cannot be read"):
        find_exercises(root)


def test_reference_names_the_function_a_code_exercise_stands_for(tmp_path):
    good = GOOD.replace('"points": 2,', '"points": 2, "reference": "q_sample",')
    (exercise,) = find_exercises(make_root(tmp_path, {"suggested/ex3_bughunt_x.py": good}))
    assert exercise.meta["reference"] == "q_sample"
    bad = GOOD.replace('"points": 2,', '"points": 2, "reference": "q sample",')
    with pytest.raises(MetadataError, match="'reference' is for a bughunt or completion"):
        find_exercises(make_root(tmp_path / "b", {"suggested/ex3_bughunt_x.py": bad}))


def test_a_files_fingerprint_is_its_code_not_its_layout_docs_metadata_or_answer():
    base = textwrap.dedent('''\
        """The exercise."""
        import math

        EXERCISE = {"id": "ex5"}
        PROMOTION = None
        WHY = ""


        def f(x):
            """What f does."""
            return 1 - x  # one minus
        ''')
    same = [base.replace('"""The exercise."""', '"""Told differently."""'),
            base.replace('"""What f does."""', "# no docstring"),
            base.replace("return 1 - x  # one minus", "return (1 -\n            x)"),
            base.replace('{"id": "ex5"}', '{"id": "ex5", "stub": "0" * 64}'),
            base.replace('PROMOTION = None', 'PROMOTION = {"date": "2026-12-21"}'),
            base.replace('WHY = ""', 'WHY = "Because the noise is still predictable."'),
            base + "\nDRAFT = {}\n"]
    other = [base.replace("1 - x", "1 + x"),
             base.replace("import math", "import math as m"),
             base.replace("def f(x)", "def f(y)").replace("1 - x", "1 - y"),
             base + "\n\nf = abs\n",                           # rebound after the def
             base + "\n\ndef f(x):\n    return x\n",          # a second def wins
             base + "\nSCALE = 2\n"]                            # a constant the code may use
    want = code_fingerprint(base, ["WHY"])
    assert want is not None and len(want) == 64
    assert [code_fingerprint(text, ["WHY"]) == want for text in same] == [True] * len(same)
    assert [code_fingerprint(text, ["WHY"]) != want for text in other] == [True] * len(other)
    assert code_fingerprint(base) != want   # the answer counts unless it is named
    assert code_fingerprint("def f(x:\n") is None


def test_the_predict_exercises_runs_copy_the_one_toy_configuration():
    """RUNS in a predict exercise is a literal (the file is read, never imported): each run is
    the exercise configuration of graders.metadata, plus at most a --break that changes it."""
    from graders.authoring.draft.knobs import BASE_ARGV
    from graders.experiment import ARGV
    from graders.metadata import TOY_ARGV, TOY_CONFIG
    assert tuple(ARGV) == BASE_ARGV == TOY_ARGV
    seen = 0
    for exercise in find_exercises(ROOT):
        if exercise.kind != "predict":
            continue
        from graders.predict.exercise import load_exercise
        for name, run in load_exercise(exercise).runs.items():
            argv, extra = run["argv"], run["argv"][len(TOY_ARGV):]
            assert tuple(argv[:len(TOY_ARGV)]) == TOY_ARGV, (exercise.id, name)
            assert extra in ([], ["--break", run["config"]["break_mode"]]), (exercise.id, name)
            if not extra:
                assert run["config"] == TOY_CONFIG, (exercise.id, name)
            assert set(run["config"]) == set(TOY_CONFIG), (exercise.id, name)
            seen += 1
    assert seen >= 3   # ex1's toy, ex2's full and few_steps
