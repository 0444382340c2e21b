"""math.sqrt: fine for a Python float (or a 0-d tensor), fails for a tensor of acp values (one
per row): the rubric's batch item alone is lost."""

import math

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "math.sqrt(acp), math.sqrt(1 - acp)",
           "killed_by": ["broadcasts"],
           "misconception": "not for a tensor of acp values"}


def forward_noise(x0, noise, acp):
    return math.sqrt(acp) * x0 + math.sqrt(1 - acp) * noise
