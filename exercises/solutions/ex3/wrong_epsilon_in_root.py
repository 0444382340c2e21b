"""A "numerical safety" epsilon inside the noise root."""

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "sqrt(acp) x0 + sqrt(1 - acp + 1e-6) noise",
           "killed_by": ["endpoints"],
           "misconception": "nearly right but not quite"}  # off by < 1e-6 except near acp = 1


def forward_noise(x0, noise, acp):
    return acp ** 0.5 * x0 + (1 - acp + 1e-6) ** 0.5 * noise
