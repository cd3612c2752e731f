"""Why the compiled learner's CUDA run left the eager one (2026-12-21, issue 18): each minibatch's mean KL and
learning rate, eager vs compiled vs an eager run from one-ulp-nudged weights, with rsl-rl's adaptive schedule
and with a fixed rate. One arm on the whole batch, the bank-parity test's toy env (tests/test_batched_bank.py).

    python experiments/diagnose_compiled_kl.py cuda     # (cpu: the same, where the two KLs agree)

Output of the H100 run: experiments/results/device-2026-12-21b/diagnose_compiled_kl.txt.
"""

import sys

sys.path.insert(0, "tests")

import test_batched_bank as t  # noqa: E402  (the parity tests' bank builder, toy env and run)
from conftest import assert_within_rounding_drift, nudge_one_ulp  # noqa: E402


def run(cfg, device: str, compile: bool = False, nudged: bool = False):
    """The run's numbers by name and, per optimizer step, (mean KL, rate before, rate after)."""
    _, bank = t._banks(1, cfg, seed=0, device=device, graphs=False, compile=compile)
    if nudged:
        nudge_one_ulp(bank.models.flat)
    steps, inner = [], bank.ppo._optimizer_step

    def recorded(grad, kl_mean):
        before = float(bank.ppo.learning_rate[0])
        inner(grad, kl_mean)
        steps.append((float(kl_mean[0]), before, float(bank.ppo.learning_rate[0])))

    bank.ppo._optimizer_step = recorded
    out = t._own_sampling_run(bank, [t._slices((0, 64))] * 2, seed=5)
    return t._run_fields(out, [bank.arm_state_dict(0)]), steps


def main(device: str) -> None:
    for name, cfg in (("adaptive", t._cfg()), ("fixed", t._cfg(schedule="fixed"))):
        (f_e, s_e), (f_c, s_c), (f_w, s_w) = (run(cfg, device), run(cfg, device, compile=True),
                                              run(cfg, device, nudged=True))
        print(f"== {name}: desired_kl {cfg.desired_kl}")
        for i, (e, c, w) in enumerate(zip(s_e, s_c, s_w, strict=True)):
            flag = " <-- lr differs" if (e[2] != c[2] or e[2] != w[2]) else ""
            print(f"step {i:2d} kl eager {e[0]:.9g} compiled {c[0]:.9g} twin {w[0]:.9g} | "
                  f"lr after e {e[2]:.6g} c {c[2]:.6g} w {w[2]:.6g}{flag}")
        try:
            assert_within_rounding_drift(f_e, f_c, f_w)
        except AssertionError as err:
            print("FAILS:", str(err).splitlines()[0])


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "cuda")
