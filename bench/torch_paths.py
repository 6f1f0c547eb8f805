"""What zenrl's private torch calls save over torch's public API, in instructions (callgrind), not seconds.

    python -m bench.torch_paths [--calls 200]

One interpreter runs every case under ``valgrind --tool=callgrind --instr-atstart=no``: torch imports
uninstrumented, and each case turns instrumentation on, zeroes the counts and dumps them when it ends
(callgrind's client requests, through a small C helper built with gcc against valgrind's callgrind.h),
so each dump holds the instructions of that case alone, whatever else loads the machine. Each case is
called once before it is counted, on one torch thread (a learner's default). The cases, on the
gradients of two 64x64 MLPs (a PPO learner's networks):

* clipping them as ``algos/base.py`` does (``gradient_norm``, ``scale_gradients``): through
  ``torch._foreach_norm`` and ``torch._foreach_mul_``, and through the public functions it falls back
  to where those are missing, ``torch.nn.utils.get_total_norm`` and ``clip_grads_with_norm_``;
* an Adam step as ``algos/adam.py`` takes it (``fused_adam_step``): through ``torch._fused_adam_``, and
  through the public function it falls back to, ``torch.optim.adam.adam(fused=True)``;
* for scale, a whole gradient step of both networks on 512 samples (a PPO minibatch): forward,
  backward, ``clip_and_step`` with zenrl's Adam;
* building a ``torch.optim.Adam`` (after the cases above, which build none), and its steps with
  ``fused=True`` and with ``foreach=True``.

It prints one row per case: instructions in all, per call, and whether ``torch._dynamo`` is imported
once the case has run. Seconds on a loaded machine would lie, so it prints none.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import subprocess
import sys
import tempfile

HELPER = r"""
#include <valgrind/callgrind.h>
void begin(void) { CALLGRIND_START_INSTRUMENTATION; CALLGRIND_ZERO_STATS; }
void end(const char *name) { CALLGRIND_DUMP_STATS_AT(name); }
"""

CASES = r"""
import contextlib, ctypes, json, sys
import torch
from zenrl.algos import adam, base

torch.set_num_threads(1)
helper = ctypes.CDLL(sys.argv[1])
calls = int(sys.argv[2])
dynamo = {}


def measure(name, step, times=calls, first_uncounted=True):
    if first_uncounted:
        step()
    helper.begin()
    for _ in range(times):
        step()
    helper.end(name.encode())
    dynamo[name] = "torch._dynamo" in sys.modules


@contextlib.contextmanager
def without(module, *names):
    # ``module``'s names of torch's private functions pointing at none: it falls back to the public ones
    kept = {name: getattr(module, name) for name in names}
    for name in names:
        setattr(module, name, "_absent_")
    try:
        yield
    finally:
        for name, value in kept.items():
            setattr(module, name, value)


torch.manual_seed(0)
nets = [torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
                            torch.nn.Linear(64, 3)) for _ in range(2)]
params = [p for net in nets for p in net.parameters()]
for p in params:
    p.grad = torch.randn_like(p)
grads = [p.grad for p in params]
states = [(torch.zeros(()), torch.zeros_like(p), torch.zeros_like(p)) for p in params]
steps, exp_avgs, exp_avg_sqs = (list(column) for column in zip(*states))


def clip():  # clip_apart_and_step's clip of one group
    base.scale_gradients(params, 10.0, base.gradient_norm(params))


def adam_step():  # Adam.step's call for one group whose states are ready
    with torch.no_grad():
        adam.fused_adam_step(params, grads, exp_avgs, exp_avg_sqs, steps, lr=1e-3, beta1=0.9, beta2=0.999,
                             weight_decay=0.0, eps=1e-8)


measure("clip: torch._foreach_norm, _foreach_mul_", clip)
with without(base, "PRIVATE_NORMS", "PRIVATE_PRODUCT"):
    measure("clip: get_total_norm, clip_grads_with_norm_", clip)
measure("adam: torch._fused_adam_", adam_step)
with without(adam, "PRIVATE_KERNEL"):
    measure("adam: torch.optim.adam.adam(fused=True)", adam_step)
x = torch.randn(512, 6, generator=torch.Generator().manual_seed(1))
optimizer = adam.Adam(params)
measure("step: 512 samples, forward to Adam",
        lambda: base.clip_and_step(optimizer, sum(net(x).logsumexp(-1).mean() for net in nets), params, 0.5))
optimizers = {}
measure("torch.optim.Adam(fused=True) built", lambda: optimizers.update(fused=torch.optim.Adam(params, fused=True)),
        times=1, first_uncounted=False)
optimizers["foreach"] = torch.optim.Adam(params, foreach=True)
measure("adam: torch.optim.Adam(fused=True).step()", optimizers["fused"].step)
measure("adam: torch.optim.Adam(foreach=True).step()", optimizers["foreach"].step)
print(json.dumps(dynamo))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=200, help="calls of each clip and Adam step")
    calls = parser.parse_args().calls
    with tempfile.TemporaryDirectory() as tmp:
        helper = os.path.join(tmp, "callgrind_requests.so")
        subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-x", "c", "-", "-o", helper], input=HELPER, text=True,
                       check=True)
        out = os.path.join(tmp, "callgrind.out")
        run = subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
                              sys.executable, "-c", CASES, helper, str(calls)],
                             capture_output=True, text=True, check=True, cwd=tmp)
        dynamo = json.loads(run.stdout.strip().splitlines()[-1])
        counts = {}
        for dump in glob.glob(out + ".*"):
            text = open(dump).read()
            name = re.search(r"^desc: Trigger: Client Request: (.*)$", text, re.M)
            if name:
                counts[name.group(1)] = int(re.search(r"^(?:summary|totals): (\d+)", text, re.M).group(1))
    width = max(map(len, dynamo))
    print(f"{'case':{width}} {'instructions':>15} {'per call':>12}  torch._dynamo imported")
    for name, imported in dynamo.items():
        per_call = f"{counts[name] / calls:12,.0f}" if ":" in name else " " * 12
        print(f"{name:{width}} {counts[name]:15,} {per_call}  {'yes' if imported else 'no'}")


if __name__ == "__main__":
    main()
