"""`python -m reference` (console script `z2r-reference`): the chapter's program,
reference/diffusion.py, run exactly as `python reference/diffusion.py` runs it (its own
`__main__` block: one-line errors, exit codes), with the same flags."""

from __future__ import annotations

import runpy


def run() -> None:
    """Run reference.diffusion as __main__ (sys.argv[1:] are its flags)."""
    runpy.run_module("reference.diffusion", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    run()
