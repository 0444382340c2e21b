"""math.sqrt: fine for a Python float, fails for a tensor of acp values (one per row)."""

import math

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "math.sqrt(acp), math.sqrt(1 - acp)",
           "killed_by": ["returns_tensor", "agrees_with_reference"]}


def forward_noise(x0, noise, acp):
    return math.sqrt(acp) * x0 + math.sqrt(1 - acp) * noise
