"""Never returns."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "while True: pass",
           "time_limit_s": 0.3, "message": "did not return within 0.3 s"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    while True:
        pass
