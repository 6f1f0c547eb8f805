"""What zenrl's private torch calls save over torch's public API, in instructions (callgrind), not seconds.

    python -m bench.torch_paths [--calls 2000]

One interpreter runs every case under ``valgrind --tool=callgrind --instr-atstart=no``: torch imports
uninstrumented, and each case turns instrumentation on, zeroes the counts and dumps them when it ends
(callgrind's client requests, through a small C helper built with gcc against valgrind's callgrind.h),
so each dump holds the instructions of that case alone, whatever else loads the machine. The cases:

* ``import torch.optim`` once torch is imported, and building a ``torch.optim.Adam`` after it, and
  whether ``torch._dynamo`` is then in ``sys.modules``;
* clipping the gradients of two 64x64 MLPs: ``torch._foreach_norm`` (``algos/base.py``), and
  ``torch.nn.utils.clip_grad_norm_`` with ``foreach=True`` and by default;
* Adam steps on the same parameters: ``torch._fused_adam_`` (``algos/adam.py``, before any torch.optim
  optimizer is built), and ``torch.optim.Adam`` with ``fused=True`` and with ``foreach=True``.

It prints one row per case: instructions in all, and per call. Seconds on a loaded machine would lie,
so it prints none.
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
import ctypes, json, sys
import torch

helper = ctypes.CDLL(sys.argv[1])
calls = int(sys.argv[2])
dynamo = {}


def measure(name, run):
    helper.begin()
    run()
    helper.end(name.encode())
    dynamo[name] = "torch._dynamo" in sys.modules


def repeat(step):
    def run():
        for _ in range(calls):
            step()
    return run


torch.manual_seed(0)
nets = [torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
                            torch.nn.Linear(64, 3)) for _ in range(2)]
params = [p for net in nets for p in net.parameters()]
for p in params:
    p.grad = torch.randn_like(p)
grads = [p.grad for p in params]


def private_clip():
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    torch._foreach_mul_(grads, torch.clamp(10.0 / (total + 1e-6), max=1.0))


states = [(torch.zeros(()), torch.zeros_like(p), torch.zeros_like(p)) for p in params]
steps, exp_avgs, exp_avg_sqs = (list(column) for column in zip(*states))


def private_adam():  # algos/adam.py's step on one group whose states are ready
    with torch.no_grad():
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, lr=1e-3, beta1=0.9, beta2=0.999,
                           weight_decay=0.0, eps=1e-8, amsgrad=False, maximize=False)


private_adam()
measure("adam: torch._fused_adam_", repeat(private_adam))
measure("clip: torch._foreach_norm", repeat(private_clip))
clip = torch.nn.utils.clip_grad_norm_
measure("clip: clip_grad_norm_(foreach=True)", repeat(lambda: clip(params, 10.0, foreach=True)))
measure("clip: clip_grad_norm_()", repeat(lambda: clip(params, 10.0)))
measure("import torch.optim", lambda: __import__("torch.optim"))
optimizers = {}
measure("torch.optim.Adam(fused=True) built", lambda: optimizers.update(fused=torch.optim.Adam(params, fused=True)))
optimizers["foreach"] = torch.optim.Adam(params, foreach=True)
for optimizer in optimizers.values():
    optimizer.step()
measure("adam: torch.optim.Adam(fused=True)", repeat(optimizers["fused"].step))
measure("adam: torch.optim.Adam(foreach=True)", repeat(optimizers["foreach"].step))
print(json.dumps(dynamo))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=2000, help="calls of each clip and Adam step")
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
    print(f"{'case':40} {'instructions':>15} {'per call':>12}  torch._dynamo imported")
    for name, imported in dynamo.items():
        per_call = f"{counts[name] / calls:12,.0f}" if ":" in name else " " * 12
        print(f"{name:40} {counts[name]:15,} {per_call}  {'yes' if imported else 'no'}")


if __name__ == "__main__":
    main()
