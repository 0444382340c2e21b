"""How a learner's code fails to answer, as the trusted side raises it (graders/evaluator/).

Every way the evaluator child can misbehave ends as one of these, with a learner-facing
message: LearnerProblem (the function raised, the file does not load), NotAttempted (it raises
NotImplementedError), LearnerStopped (no reply in time, the child died, or it sent a frame
that is malformed or oversized; the child is then killed, with anything it started).
"""

from __future__ import annotations

# Why an import of the reference fails in a grading child (process.py, LIBRARY): an answer
# that imports the reference's function is no answer, since an exercise asks for that function.
NO_REFERENCE = ("imports the chapter's reference program, which is not there when your code is "
                "graded: a graded function must be your own code, so write the formula out")


class LearnerProblem(Exception):
    """The learner's code could not do what was asked; `str()` is a learner-facing message."""


class NotAttempted(LearnerProblem):
    """The learner's code raises NotImplementedError: the stub is still the stub."""


class LearnerStopped(BaseException):
    """No more calls can be made: a call ran past its limit, the child died, or it broke the
    protocol (`kind`: "timeout", "crashed" or "protocol"). A BaseException, so that neither
    Hypothesis (no shrinking: every shrink step would wait out the limit again) nor a
    property's own `except Exception` swallows it."""

    def __init__(self, message: str, kind: str = "timeout"):
        super().__init__(message)
        self.message = message
        self.kind = kind


def without_reference(problem: str, who: str, library: dict) -> str:
    """`problem`, or NO_REFERENCE when it is a missing reference package in a grading child."""
    if "reference" not in library and "No module named 'reference" in problem:
        return f"{who} {NO_REFERENCE} ({problem})"
    return problem
