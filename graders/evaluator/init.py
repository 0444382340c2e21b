"""PID 1 of an evaluator's sandbox: starts the child, reaps everything, and ends it all.

bubblewrap runs this (`--as-pid-1`) as root, before any uid is dropped, so that the process
the sandbox's life hangs on is not one learner code can signal or trace: its parent-death
signal (bubblewrap's --die-with-parent, kept because this process never changes its
credentials) kills it when the grader dies, and the kernel then kills every process of the
PID namespace. It reaps every process the child leaves, so their CPU time reaches the grader
through its children's time. Stdlib only, run with `python -I -S`.

    init.py COMMAND [ARG...]     exit status: the command's, or 128 + the signal that ended it
"""

import os
import signal
import sys


def main(argv: list[str]) -> int:
    child = os.fork()
    if child == 0:
        try:
            os.execv(argv[0], argv)
        finally:
            os._exit(127)
    status = 0
    while True:
        try:
            pid, how = os.wait()
        except ChildProcessError:
            return status
        except InterruptedError:
            continue
        if pid == child:
            status = os.waitstatus_to_exitcode(how)
            status = 128 - status if status < 0 else status
            # whatever the child left behind ends now, and is reaped (its CPU time counts)
            try:
                os.kill(-1, signal.SIGKILL)
            except OSError:  # nothing left, or (never expected) not allowed
                pass


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
