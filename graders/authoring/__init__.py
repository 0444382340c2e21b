"""What an author of the chapter's exercises uses, apart from what grades a submission.

The generator (`draft/`), the kill matrix of the stored variants (`variants/`), the promotion
gate and its move (`evidence*.py`, `page_check.py`, `transaction.py`, `promote.py`), a predict
exercise's authoring check (`predict_claims.py`), and the two things an instructor ships: the
Gradescope bundle (`bundle.py`) and the learner release (`release.py`).

These use the grading runtime (the rest of `graders/`); the runtime never imports this package
(tests/test_architecture.py), so a submission is graded, in a class or on Gradescope, by code
that none of this can change.
"""
