"""The probe behind probe_H100.txt (2026-12-22, H100): the compiled bf16 test's distances and the one bf16
learner's rate for four ways of adding each layer's bias, each put in place of ``stacked_models.affine``:

    bmm_add   bmm in bf16, then the bias rounded to bf16 added in bf16 (a6a69b7's forward)
    baddbmm   baddbmm(bias in bf16, h, w): the gemm's epilogue adds in fp32 (71c70cf's forward)
    fp32out   bmm(..., out_dtype=float32), then the fp32 bias (torch 2.11: no derivative)
    add32     bmm in bf16, its product cast to fp32, the fp32 bias added (the library's ``affine``, 46ded1e)

The run that made probe_H100.txt (on a6a69b7) patched a copy of ``StackedActorCritic.forward`` with these
four forms; since 46ded1e the layer's arithmetic is ``stacked_models.affine``, which this version replaces.

    python experiments/results/device-2026-12-22c/probe_bias_form.py FORM test    # the compiled bf16 test
    python experiments/results/device-2026-12-22c/probe_bias_form.py FORM bench   # one learner, 4096 worlds
    python experiments/results/device-2026-12-22c/probe_bias_form.py FORM cputest # the CPU test (its record
                                                          # of bmm's dtypes fails the baddbmm form: no bmm)
"""

import runpy
import sys

import torch

sys.path[:0] = ["tests", "experiments"]
from orso_warp import stacked_models  # noqa: E402


def bmm_add(h, w, b, n, s):
    out = w.shape[-1]
    return (torch.bmm(h, w).view(n, s, -1, out) + b.to(h.dtype).unsqueeze(1)).view(n * s, -1, out)


def baddbmm(h, w, b, n, s):
    b = b.to(h.dtype)
    return torch.baddbmm(b.unsqueeze(1).expand(n, s, *b.shape[1:]).reshape(n * s, *b.shape[1:]), h, w)


def fp32out(h, w, b, n, s):
    out = w.shape[-1]
    p = torch.bmm(h, w, out_dtype=torch.float32) if h.dtype == torch.bfloat16 else torch.bmm(h, w)
    return (p.view(n, s, -1, out) + b.unsqueeze(1)).view(n * s, -1, out)


forms = {"bmm_add": bmm_add, "baddbmm": baddbmm, "fp32out": fp32out, "add32": stacked_models.affine}
form, what = sys.argv[1], sys.argv[2]
stacked_models.affine = forms[form]
print("form", form, what, flush=True)
if what in ("test", "cputest"):
    import test_batched_bank as t  # noqa: E402

    try:
        t._bf16_against_fp32("cuda", graphs=True, compile=True) if what == "test" else t._bf16_against_fp32()
        print(form, "test passed")
    except AssertionError as e:
        print(form, "test FAILED", (str(e).splitlines() or ["(an assertion without a message)"])[0])
else:
    sys.argv = ["bench_train.py", "--no-stock", "--steps", "2", "--warmup", "1", "--iters-per-step", "0",
                "--worlds", "4096", "--ks", "1"] + sys.argv[3:]
    runpy.run_path("experiments/bench_train.py", run_name="__main__")
