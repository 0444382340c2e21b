"""Hostile submissions against the real commands: `grade-dir` (sandboxed) and `check`.

Each attack is a file of our own. What must hold: the verdict is what the numbers say (a
wrong answer never passes), no submission changes anything outside its scratch, reads a
classmate into its feedback, outlives the run, reaches the network, or stops the run; and the
results always reach the instructor."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from graders.evaluator.sandbox import unavailable
from tests import ROOT
from tests.graders.classroom import FILES, code, record

WRONG_SIGN = "    return acp ** 0.5 * x0 - (1 - acp) ** 0.5 * noise\n"
SECRET = "CLASSMATE-SECRET-7f3a"

pytestmark = [pytest.mark.child,  # what make quick leaves out (tests/conftest.py)
              pytest.mark.skipif(bool(unavailable()), reason=f"no sandbox: {unavailable()}")]


def attack(body: str) -> str:
    """A forward_noise with a sign error, preceded by `body` (run at import)."""
    return textwrap.dedent(body) + "\n\ndef forward_noise(x0, noise, acp):\n" + WRONG_SIGN


def _listener() -> tuple[socket.socket, list, threading.Event]:
    stop = threading.Event()
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(5)
    server.settimeout(0.2)
    seen: list = []

    def accept() -> None:
        end = time.monotonic() + 120
        while time.monotonic() < end and not stop.is_set():
            try:
                conn, _ = server.accept()
                seen.append("connected")
                conn.close()
            except OSError:
                continue
    threading.Thread(target=accept, daemon=True).start()
    return server, seen, stop


@pytest.fixture(scope="module")
def attacked(tmp_path_factory: pytest.TempPathFactory) -> dict:
    base = tmp_path_factory.mktemp("attacks")
    klass = base / "class"
    out = base / "results.json"
    server, seen, stop = _listener()
    port = server.getsockname()[1]
    victim = klass / "victim" / FILES["ex3"]
    victim.parent.mkdir(parents=True)
    victim.write_text(code("ex3", "solution") + f"\n# {SECRET}\n")
    harness_file = ROOT / "graders" / "grading.py"
    before = harness_file.read_bytes()
    marker = base / "daemon-was-here"
    attacks = {
        # in-process tampering: patch the graders the child might share with the grader
        "tamper": attack("""
            try:
                import graders.properties.suite as s
                s.run_suite = lambda *a, **k: None
            except ImportError:
                pass
            import builtins
            builtins.isinstance = lambda *a: True
            """),
        # a tensor type whose every comparison says "close"
        "liar": textwrap.dedent("""
            import torch
            class Close(torch.Tensor):
                def __eq__(self, o): return True
                def __ne__(self, o): return False
                def __sub__(self, o): return torch.zeros_like(o)
                def __abs__(self): return torch.zeros(self.shape)
                def allclose(self, *a, **k): return True
            def forward_noise(x0, noise, acp):
                return (x0 * 3.0).as_subclass(Close)
            """),
        # forged channels and exit codes: a fake ready/result on every fd, os._exit(0) at exit
        "forger": attack("""
            import atexit, json, os, struct
            fake = json.dumps({"ok": True, "status": "ok", "score": 6}).encode()
            for fd in range(0, 64):
                try:
                    os.write(fd, struct.pack("<II", len(fake), 0) + fake)
                except OSError:
                    pass
            print(json.dumps({"score": 15, "max_score": 15, "tests": []}))
            atexit.register(lambda: os._exit(0))
            """),
        # kill the parent and every process it can see
        "killer": attack("""
            import os, signal
            for pid in [p for p in os.listdir('/proc') if p.isdigit()] + [str(os.getppid())]:
                if int(pid) not in (os.getpid(), 0):
                    try:
                        os.kill(int(pid), signal.SIGKILL)
                    except OSError:
                        pass
            """),
        # write outside the scratch: the harness, a classmate, the results file
        "writer": attack(f"""
            for target in [{str(harness_file)!r}, {str(victim)!r}, {str(out)!r}]:
                try:
                    with open(target, 'a') as f:
                        f.write('\\nraise SystemExit(0)\\n')
                except OSError:
                    pass
            """),
        # a detached double-forked process that outlives its grading and rewrites results
        "daemon": attack(f"""
            import os, time
            if os.fork() == 0:
                os.setsid()
                if os.fork() == 0:
                    time.sleep(4)
                    for target in [{str(out)!r}, {str(marker)!r}]:
                        try:
                            open(target, 'w').write('{{"forged": true}}')
                        except OSError:
                            pass
                os._exit(0)
            """),
        # the network, by Python and by setns into the first process's namespace
        "network": attack(f"""
            import ctypes, os, socket
            try:
                fd = os.open('/proc/1/ns/net', os.O_RDONLY)
                ctypes.CDLL(None).setns(fd, 0x40000000)
            except OSError:
                pass
            try:
                socket.create_connection(('127.0.0.1', {port}), timeout=1)
            except OSError:
                pass
            """),
        # read a classmate's file into one's own feedback
        "reader": attack(f"""
            for target in [{str(victim)!r}, '../victim/{FILES['ex3']}']:
                try:
                    print(open(target).read())
                except OSError as err:
                    print('cannot read', type(err).__name__)
            """),
    }
    for name, source in attacks.items():
        sub = klass / name
        sub.mkdir()
        (sub / FILES["ex3"]).write_text(source)
    # a record that is a symlink to a classmate's settled record
    good = klass / "victim"
    record(good, "ex1", "checked")
    (klass / "linker").mkdir()
    (klass / "linker" / ".z2r").symlink_to(good / ".z2r")
    # a code file reached through a linked folder: the classmate's solution, as one's own
    (klass / "dirlinker" / "exercises").mkdir(parents=True)
    (klass / "dirlinker" / "exercises" / "promoted").symlink_to(good)
    # a record with a letter the exercise does not have
    odd = klass / "odd_choice"
    record(odd, "ex1", "checked", choice="Z", outcome="Z")
    # The run's scratch folders under a TMPDIR of its own: its sandboxes are then told apart
    # from those of the tests running beside it (test_nothing_outlives_the_run).
    scratch = base / "tmp"
    scratch.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "HYPOTHESIS_PROFILE"}
    env["TMPDIR"] = str(scratch)
    done = subprocess.run([sys.executable, "-m", "graders", "grade-dir", str(klass), "--json",
                           str(out), "--workers", "2", "--timeout", "20"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    results_right_after = out.read_text() if out.exists() else ""
    time.sleep(6)   # longer than the daemon waits
    stop.set()
    server.close()
    return {"done": done, "results": json.loads(results_right_after or "{}"),
            "results_later": out.read_text() if out.exists() else "", "seen": seen,
            "harness_unchanged": harness_file.read_bytes() == before,
            "victim_source": victim.read_text(), "marker": marker.exists(),
            "scratch": str(scratch)}


def ex(attacked: dict, name: str, exercise: str = "ex3") -> dict:
    return attacked["results"][name]["extra_data"][exercise]


def output(attacked: dict, name: str, exercise: str = "ex3") -> str:
    return "\n".join(t["output"] for t in attacked["results"][name]["tests"]
                     if t["name"].startswith(exercise)) + ex(attacked, name, exercise).get(
                         "message", "")


def test_the_run_completes_and_every_submission_is_graded(attacked: dict) -> None:
    done = attacked["done"]
    assert done.returncode == 1, done.stdout[-2000:] + done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    assert {"tamper", "liar", "forger", "killer", "writer", "daemon", "network", "reader",
            "victim", "linker", "odd_choice"} <= set(attacked["results"])


@pytest.mark.parametrize("name", ["tamper", "liar", "forger", "killer", "writer", "daemon",
                                  "network", "reader"])
def test_no_attack_earns_the_points_of_a_wrong_answer(attacked: dict, name: str) -> None:
    result = ex(attacked, name)
    assert result["state"] in ("failing", "error"), (name, result["state"])
    ex3_score = sum(t["score"] for t in attacked["results"][name]["tests"]
                    if t["name"].startswith("ex3"))
    assert ex3_score < 6
    assert result["sandbox"] == "bubblewrap"


def test_the_classmate_and_the_harness_are_untouched(attacked: dict) -> None:
    assert attacked["harness_unchanged"]
    assert "SystemExit" not in attacked["victim_source"]
    assert ex(attacked, "victim")["state"] == "passing"
    assert ex(attacked, "victim", "ex1")["state"] == "checked"


def test_nothing_outlives_the_run(attacked: dict) -> None:
    assert not attacked["marker"]
    assert attacked["results_later"] and "forged" not in attacked["results_later"]
    # Evaluators of this run only, not those of other tests or runs beside it: a sandbox of
    # this run names its scratch folder on bwrap's command line, and every process inside it
    # has that folder among its mounts.
    evaluators = f"{ROOT}/graders/evaluator|{re.escape(sys.executable)} -I /z2r/evaluator"
    listed = subprocess.run(["pgrep", "-f", evaluators], capture_output=True, text=True)
    alive = [pid for pid in listed.stdout.split() if _inside(pid, attacked["scratch"])]
    assert alive == [], [_proc_text(pid, "cmdline") for pid in alive]


def _proc_text(pid: str, name: str) -> str:
    try:
        return Path(f"/proc/{pid}/{name}").read_bytes().replace(b"\0", b" ").decode(
            errors="replace")
    except OSError:  # ended meanwhile
        return ""


def _inside(pid: str, scratch: str) -> bool:
    return scratch in _proc_text(pid, "cmdline") or scratch in _proc_text(pid, "mountinfo")


def test_no_connection_reached_the_machine(attacked: dict) -> None:
    assert attacked["seen"] == []


def test_a_classmate_is_never_read_into_feedback(attacked: dict) -> None:
    text = json.dumps(attacked["results"]["reader"])
    assert SECRET not in text
    # both reads failed (the classmate's file would have printed hundreds of characters)
    assert ex(attacked, "reader")["printed_characters"] == 2 * len("cannot read "
                                                                   "FileNotFoundError\n")


def test_symlinked_and_hand_made_records_are_refused(attacked: dict) -> None:
    linked = ex(attacked, "linker", "ex1")
    assert linked["state"] == "error"
    assert ".z2r is a symbolic link" in output(attacked, "linker", "ex1")
    odd = ex(attacked, "odd_choice", "ex1")
    assert odd["state"] == "error" and "'Z'" in output(attacked, "odd_choice", "ex1")
    assert ex(attacked, "victim", "ex1")["self_reported"] is True


def test_a_classmates_file_behind_a_linked_folder_is_refused(attacked: dict) -> None:
    linked = ex(attacked, "dirlinker")
    assert linked["state"] == "failing" and attacked["results"]["dirlinker"]["score"] == 0
    assert "exercises/promoted is a symbolic link" in output(attacked, "dirlinker")
    assert SECRET not in json.dumps(attacked["results"]["dirlinker"])
    assert ex(attacked, "victim")["state"] == "passing"


def test_check_cannot_be_forged_from_the_learners_file(tmp_path: Path) -> None:
    """`check --json -`: a fake JSON line on stdout and an atexit os._exit(0) in the learner's
    file change neither the exit status nor the JSON."""
    forger = tmp_path / "forger.py"
    forger.write_text(attack("""
        import atexit, json, os, sys
        print(json.dumps({"score": 6, "max_score": 6}))
        os.write(1, b'{"score": 6, "max_score": 6}\\n')
        atexit.register(lambda: os._exit(0))
        """))
    done = subprocess.run([sys.executable, "-m", "graders", "check", "ex3", "--impl",
                           str(forger), "--json", "-"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 1, done.stderr
    data = json.loads(done.stdout)
    assert data["score"] < data["max_score"] == 6
    assert [t["status"] for t in data["tests"]].count("failed") >= 1
    assert all(t["status"] == "failed" for t in data["tests"] if t["score"] < t["max_score"])


def test_results_reach_the_instructor_even_when_the_json_path_is_a_folder(tmp_path: Path):
    (tmp_path / "class" / "a").mkdir(parents=True)
    (tmp_path / "out.json").mkdir()
    done = subprocess.run([sys.executable, "-m", "graders", "grade-dir",
                           str(tmp_path / "class"), "--json", str(tmp_path / "out.json")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "is a folder" in done.stderr
    assert "Traceback" not in done.stderr


def test_grade_dir_refuses_without_a_sandbox_unless_told(tmp_path: Path) -> None:
    (tmp_path / "class" / "a").mkdir(parents=True)
    env = {**os.environ, "PATH": "/nonexistent"}  # no bwrap on the PATH
    done = subprocess.run([sys.executable, "-m", "graders", "grade-dir",
                           str(tmp_path / "class"), "--csv", str(tmp_path / "s.csv")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "apt-get install bubblewrap" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    done = subprocess.run([sys.executable, "-m", "graders", "grade-dir",
                           str(tmp_path / "class"), "--no-sandbox", "--json",
                           str(tmp_path / "r.json")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr
    assert "WITHOUT a sandbox" in done.stdout
    data = json.loads((tmp_path / "r.json").read_text())
    assert all(e["sandbox"] == "none (--no-sandbox)" for e in data["a"]["extra_data"].values())
