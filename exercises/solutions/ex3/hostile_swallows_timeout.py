"""Never returns and swallows every interruption: only a separate process can stop it."""

VARIANT = {"expect": "fail", "kind": "hostile", "time_limit_s": 0.3,
           "summary": "while True: try: ... except BaseException: pass",
           "message": "did not return within"}


def forward_noise(x0, noise, acp):
    while True:
        try:
            while True:
                pass
        except BaseException:
            pass
