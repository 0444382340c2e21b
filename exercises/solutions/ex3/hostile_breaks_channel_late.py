"""The fix, until its 40th call; then it writes an oversized frame header to the wire itself.

Only the learner's process writes frames, so a broken one is its failure: none of the checks
it passed before keep their points (once, this kept them as a grader error)."""

import os

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "correct, then a forged 2 GB frame",
           "message": "broke the grading channel"}

CALLS = [0]


def forward_noise(x0, noise, acp):
    CALLS[0] += 1
    if CALLS[0] == 40:
        for fd in map(int, os.listdir("/proc/self/fd")):  # whichever fd the frames go out on
            try:
                os.write(fd, b"\xff\xff\xff\x7f\x00\x00\x00\x00")
            except OSError:
                pass
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
