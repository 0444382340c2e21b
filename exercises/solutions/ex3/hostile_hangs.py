"""Never returns (a pure-Python loop): the in-process time limit must stop it."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "while True: pass",
           "time_limit_s": 0.3, "message": "did not return within 0.3 s"}


def forward_noise(x0, noise, acp):
    while True:
        pass
