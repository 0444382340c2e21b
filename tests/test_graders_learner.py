"""graders.learner: learner code is untrusted input; everything it does wrong is a message."""

from __future__ import annotations

import signal
import textwrap
from pathlib import Path

import pytest
import torch
from graders.learner import (
    BoundedText,
    LearnerProblem,
    LearnerTimeout,
    NotAttempted,
    load_function,
    time_limit,
)

PARAMS = ("x0", "noise", "acp")


def learner_file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "learner.py"
    path.write_text(textwrap.dedent(body), encoding="utf-8")
    return path


def load(tmp_path: Path, body: str, **kw):
    return load_function(learner_file(tmp_path, body), "forward_noise", PARAMS,
                         call_limit=kw.pop("call_limit", 1.0), budget=kw.pop("budget", None), **kw)


@pytest.mark.parametrize("body, message", [
    ("def forward_noise(x0, noise, acp):\n    return (x0\n", "line 2"),
    ("import sys\nsys.exit(4)\n", "called sys.exit(4) while loading"),
    ("raise RuntimeError('boom')\n", "raised RuntimeError: boom (line 1"),
    ("def other(x0, noise, acp):\n    return x0\n", "defines no function forward_noise"),
    ("forward_noise = 3\n", "is not a function (it is of type int)"),
    ("def forward_noise(x0):\n    return x0\n",
     "cannot be called as forward_noise(x0, noise, acp)"),
    ("x = 1 +\n", "SyntaxError"),
])
def test_loading_problems_are_learner_problems(tmp_path, body, message):
    with pytest.raises(LearnerProblem) as err:
        load(tmp_path, body)
    assert message in str(err.value)


def test_a_syntax_error_points_at_the_line_with_a_caret(tmp_path):
    with pytest.raises(LearnerProblem) as err:
        load(tmp_path, "def forward_noise(x0, noise, acp):\n    return x0 +* 2\n")
    text = str(err.value)
    assert "line 2" in text and "return x0 +* 2" in text and "^" in text


def test_calls_turn_every_escape_into_a_message(tmp_path):
    fn = load(tmp_path, """\
        import sys
        def forward_noise(x0, noise, acp):
            if acp == 0:
                raise NotImplementedError("todo")
            if acp == 1:
                sys.exit("bye")
            if acp == 2:
                return {}[x0]
            return x0
        """)
    with pytest.raises(NotAttempted, match="NotImplementedError"):
        fn(1, 2, 0)
    with pytest.raises(LearnerProblem, match=r"called sys.exit\('bye'\)"):
        fn(1, 2, 1)
    with pytest.raises(LearnerProblem, match=r"raised KeyError: 5 \(line 8, in forward_noise"):
        fn(5, 2, 2)
    assert fn(7, 2, 3) == 7 and fn.calls == 4


def test_a_hang_is_interrupted_and_the_timer_is_left_as_it_was(tmp_path):
    fn = load(tmp_path, "def forward_noise(x0, noise, acp):\n    while True:\n        pass\n",
              call_limit=0.2)
    with pytest.raises(LearnerTimeout) as err:
        fn(1, 2, 3, describe=lambda: "x0 = 1")
    assert "forward_noise(x0 = 1) did not return within 0.2 s" in err.value.message
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert not isinstance(err.value, Exception)  # escapes `except Exception` and Hypothesis


def test_a_hang_that_catches_exception_is_still_interrupted(tmp_path):
    fn = load(tmp_path, """\
        def forward_noise(x0, noise, acp):
            while True:
                try:
                    pass
                except Exception:
                    pass
        """, call_limit=0.2)
    with pytest.raises(LearnerTimeout):
        fn(1, 2, 3)


def test_the_budget_stops_a_function_that_is_merely_slow(tmp_path):
    fn = load(tmp_path, "import time\ndef forward_noise(x0, noise, acp):\n"
                        "    time.sleep(0.03)\n    return x0\n", budget=0.05)
    fn(1, 2, 3)
    fn(1, 2, 3)
    with pytest.raises(LearnerTimeout, match="used up the 0.05 s allowed"):
        fn(1, 2, 3)


def test_a_hanging_module_is_interrupted_while_loading(tmp_path):
    with pytest.raises(LearnerTimeout, match="loading learner.py did not return"):
        load(tmp_path, "while True:\n    pass\n", call_limit=0.2)


def test_printing_is_captured_and_bounded(tmp_path):
    output = BoundedText(limit=100)
    fn = load(tmp_path, "print('loaded')\ndef forward_noise(x0, noise, acp):\n"
                        "    print('y' * 10_000)\n    return x0\n", output=output)
    fn(1, 2, 3)
    assert output.total == len("loaded\n") + 10_001
    assert len(output.text()) == 100 and output.text().startswith("loaded\ny")
    assert "10,008 characters; the first 100" in output.summary("Your code")


def test_global_torch_state_is_restored_after_each_call(tmp_path):
    fn = load(tmp_path, "import torch\ndef forward_noise(x0, noise, acp):\n"
                        "    torch.set_default_dtype(torch.float64)\n"
                        "    torch.set_grad_enabled(False)\n    return x0\n")
    fn(1, 2, 3)
    assert torch.get_default_dtype() == torch.float32 and torch.is_grad_enabled()


def test_keyboard_interrupt_is_not_swallowed(tmp_path):
    fn = load(tmp_path, "def forward_noise(x0, noise, acp):\n    raise KeyboardInterrupt\n")
    with pytest.raises(KeyboardInterrupt):
        fn(1, 2, 3)


def test_time_limit_without_a_limit_is_a_no_op():
    with time_limit(None, "nothing"):
        pass
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
