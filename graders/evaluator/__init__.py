"""The one place untrusted code runs: an evaluator child process, spoken to in plain data.

The trusted side (`process.py`, `remote.py`, and everything that decides a grade) never
imports a learner's file. It starts `child.py` in a fresh interpreter, in a sandbox
(`sandbox.py`, `seccomp.py`) when one can be had, hands it a private copy of the file, and
sends it calls: tensors as float64 bytes with their dtype and shape. The child sends back what
the learner's function returned and what its tensor arguments hold afterwards, as numbers and
shapes only (`wire.py`). From those the trusted side rebuilds its own tensors, so a learner's
type can lie about nothing, and an in-place change shows in the numbers sent back.

- `process.py`: Limits and the Evaluator (the child started, spoken to, limited and ended).
- `remote.py`: RemoteFunction (the learner's function as the trusted side calls it), the
  rebuild of what it returns (a tensor of our own, or a Returned), `toy_runs_with`.
- `errors.py`: LearnerProblem, NotAttempted and LearnerStopped, the learner-facing ends of
  every way the child can misbehave.
- `text.py`: `escaped`, through which every text that comes from the child reaches a report:
  a learner's print or error message cannot clear a terminal, move its cursor or reorder
  what an instructor reads.

This package's own module imports nothing: each importer names the module it needs.
"""
