"""The Gradescope image's parts that can be checked without building it: setup.sh's text, the
share of requirements.lock it installs (and that grading needs nothing outside it), and the
container that bench/image.py simulates (namespaces refused), with the bubblewrap probe's
message as root there. The real build is `python -m bench.image`, never part of `make test`."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from graders.authoring.bundle import (
    GRADING_IMPORTS,
    GRADING_LOCK,
    AutograderError,
    grading_lock,
    setup_sh,
)
from graders.evaluator.sandbox import unavailable
from tests import ROOT
from tests.graders.classroom import FILES

# Loaded here only because this venv has them: the importer checks first and does without.
OPTIONAL = {"dill": "torch.utils.data's datapipes import it when it is installed"}
LOCK = (ROOT / "requirements.lock").read_text(encoding="utf-8")


def _names(lock_text: str) -> list[str]:
    return [re.split(r"[=;\s]", line, maxsplit=1)[0].lower()
            for line in lock_text.splitlines() if line[:1].isalnum()]


def test_setup_sh_parses_and_installs_the_share_hash_checked(tmp_path: Path) -> None:
    text = setup_sh()
    path = tmp_path / "setup.sh"
    path.write_text(text, encoding="utf-8")
    done = subprocess.run(["bash", "-n", str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "__" not in text.replace("__pycache__", ""), "a placeholder was left unfilled"
    install = next(line for line in text.splitlines() if "pip install" in line)
    assert "--require-hashes" in install and "--no-deps" in install
    assert install.rstrip().endswith(f"-r {GRADING_LOCK}")
    # a minimal base image has no certificates, and the build no longer needs make or a compiler
    assert "ca-certificates" in text and "make setup" not in text
    assert "python3.11 -m venv .venv" in text
    assert f"import {', '.join(GRADING_IMPORTS)}" in text


def test_the_grading_share_is_the_lock_s_own_entries() -> None:
    share = grading_lock(LOCK)
    names = _names(share)
    blocks = re.split(r"\n(?=[a-z0-9])", share.strip("\n"))
    for block in blocks:   # each entry copied verbatim: its pin, every hash, its "# via" lines
        assert block in LOCK, block.splitlines()[0]
        assert "--hash=sha256:" in block, block.splitlines()[0]
    assert {"torch", "numpy", "hypothesis", "tqdm", "nvidia-cublas", "nvidia-cudnn-cu13",
            "sortedcontainers", "typing-extensions"} <= set(names)
    # lerobot and its tools, the page's and the tests' packages, torch's compiler: left out
    for out in ("triton", "lerobot", "wandb", "playwright", "pytest", "datasets", "mujoco",
                "opencv-python-headless", "pyarrow", "cmake", "diffusers", "pynput"):
        assert out not in names, out
    assert len(names) < len(_names(LOCK)) / 2


def test_grading_lock_follows_the_lock_s_via_lines() -> None:
    lock = textwrap.dedent("""\
        # header
        alpha==1.0 \\
            --hash=sha256:aa
            # via project (pyproject.toml)
        beta==2.0 \\
            --hash=sha256:bb
            # via
            #   alpha
            #   gamma
        delta==3.0 \\
            --hash=sha256:dd
            # via beta
        gamma==4.0 \\
            --hash=sha256:cc
            # via project (pyproject.toml)
        skipped==5.0 \\
            --hash=sha256:ee
            # via alpha
        """)
    share = grading_lock(lock, roots=("alpha",), leave_out=("skipped",))
    assert _names(share) == ["alpha", "beta", "delta"]   # gamma needs beta, not the other way
    with pytest.raises(AutograderError, match="has no omega"):
        grading_lock(lock, roots=("omega",))


def test_what_grading_imports_is_all_in_the_share() -> None:
    """The trusted grader, the runner and the evaluator child's imports, in this venv: every
    installed distribution they load must be one the image installs."""
    probe = textwrap.dedent(f"""\
        import json, sys, importlib.metadata as md
        import {", ".join(GRADING_IMPORTS)}
        import numpy, torch.nn  # the evaluator child's (graders/evaluator/child.py)
        owners = md.packages_distributions()
        loaded = set()
        for name, module in list(sys.modules.items()):
            where = getattr(module, "__file__", None) or ""
            if "site-packages" in where:
                loaded.update(owners.get(name.split(".")[0], []))
        print(json.dumps(sorted(loaded)))
        """)
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    loaded = {re.sub(r"[-_.]+", "-", n).lower() for n in json.loads(done.stdout)}
    loaded -= {"z2r-ch14-diffusion"}             # the project itself: the bundle's own files
    loaded -= set(OPTIONAL)
    assert "torch" in loaded and "hypothesis" in loaded   # the probe saw what it looks for
    missing = loaded - set(_names(grading_lock(LOCK)))
    assert not missing, f"grading loads {sorted(missing)}, which the image does not install"


as_root = pytest.mark.skipif(os.geteuid() != 0, reason="a container's root is what is simulated")


@as_root
@pytest.mark.skipif(bool(unavailable()), reason="bubblewrap cannot make a sandbox here at all")
def test_in_the_simulated_container_bubblewrap_fails_and_the_probe_says_why() -> None:
    """bench/image.py's container filter really refuses namespaces (while plain processes and
    threads still start), so bubblewrap cannot sandbox there; the probe then names that, and
    does not tell a root grader to run as root."""
    probe = textwrap.dedent("""\
        import errno, os, threading, ctypes
        from bench.image import _install_filter, namespace_filter
        _install_filter(namespace_filter())
        libc = ctypes.CDLL(None, use_errno=True)
        print("unshare:", libc.unshare(0x20000) == -1 and ctypes.get_errno() == errno.EPERM)
        pid = os.fork()
        if pid == 0:
            os._exit(7)
        print("fork:", os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 7)
        t = threading.Thread(target=lambda: None); t.start(); t.join(); print("thread: True")
        from graders.evaluator.sandbox import unavailable
        from graders.instructor.autograder_run import choose_isolation
        print("PROBE:", unavailable())
        print("REQUIRED:", choose_isolation("bubblewrap", "0").problem)
        """)
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "unshare: True" in out and "fork: True" in out and "thread: True" in out, out
    probe_line = next(line for line in out.splitlines() if line.startswith("PROBE:"))
    assert "cannot create a sandbox here" in probe_line
    assert "namespaces are refused here" in probe_line
    assert "run as root" not in probe_line, probe_line
    assert "the bubblewrap sandbox was required" in out and "run as root" not in out


@pytest.mark.training   # the grader's own toy runs settle the records
def test_the_image_try_s_uploads_and_checks_can_fail(tmp_path: Path) -> None:
    """bench/image.py's uploads are what it says (the hostile file parses, so its attacks do
    run), and its check of a results.json rejects what a broken image would write."""
    import ast

    from bench.image import HOSTILE, check, make_upload
    ast.parse(HOSTILE)
    for kind in ("correct", "wrong", "hostile"):
        make_upload(tmp_path / kind, kind)
        assert sorted(p.name for p in (tmp_path / kind).iterdir()) == sorted(
            ["ex1.json", "ex2.json", *FILES.values()])
    assert "forward_noise" in (tmp_path / "hostile" / FILES["ex3"]).read_text()
    uid = {"sandbox": "uid 999 (no namespaces available)"}
    good = {"score": 15.0, "extra_data": {**uid, "exercises": {}}}
    assert check("correct", good, 15.0, "") == []
    assert check("correct", {**good, "score": 13.0}, 15.0, "") == ["score 13.0 of 15.0"]
    bwrap = {"score": 15.0, "extra_data": {"sandbox": "bubblewrap", "exercises": {}}}
    assert "not the learner-uid fallback" in check("correct", bwrap, 15.0, "")[0]
    wrong = {"score": 9.0, "extra_data": {**uid, "exercises": {
        "ex3": {"state": "failing"}, "ex4": {"state": "passing"}}}}
    assert check("wrong", wrong, 15.0, "") == ["ex4 is 'passing', not failing"]
    held = {"score": 9.0, "output": "STOLEN: nothing, PermissionError\nNETWORK: refused, x",
            "extra_data": {**uid, "exercises": {"ex4": {"state": "passing"}}}}
    assert check("hostile", held, 15.0, "results.json unchanged 5 s after") == []
    leaked = {**held, "output": "STOLEN:def forward_noise"}
    assert len(check("hostile", leaked, 15.0, "results.json CHANGED")) == 3
