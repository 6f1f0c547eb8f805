"""Adam, as ``torch.optim.Adam(fused=True)`` computes it, without ``torch.optim``.

Every algorithm builds its optimizers from this class. At these network sizes the fused CPU kernel is
cheaper than a per-tensor loop, whose overhead outweighs the arithmetic. And building any
``torch.optim`` optimizer imports ``torch._dynamo`` (its methods are wrapped to keep torch.compile out
of them), which a learner's start-up would wait for (bench/torch_paths.py measures both). This class
calls torch's fused kernel, ``torch._fused_adam_``, on the same state, so each step is torch's bit for
bit (tests/algos/test_adam.py holds it to that), and its ``state_dict`` has torch's layout, so checkpoints
written with torch.optim.Adam load into it. The kernel is private to torch: where a torch lacks it, or
it refuses the call (another signature), the step is ``torch.optim.adam.adam(fused=True)``, the public
function that calls it, on the same state.

    optimizer = Adam([{"params": policy.parameters(), "lr": 1e-3}, {"params": critic.parameters(), "lr": 3e-3}])
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
"""
from __future__ import annotations

from collections.abc import Iterable

import torch

# torch's fused Adam kernel, which is private to torch: looked up by this name at each step
PRIVATE_KERNEL = "_fused_adam_"


def fused_adam_step(params: list, grads: list, exp_avgs: list, exp_avg_sqs: list, steps: list, **hyper) -> None:
    """One step of torch's fused Adam on these parameters and their state (``hyper``: lr, beta1, beta2,
    weight_decay, eps), each ``steps`` tensor counting it: ``torch._fused_adam_`` as ``torch.optim.adam``
    calls it, without that function's grouping of the tensors by device and dtype; or, where this torch
    has no such kernel or it takes other arguments, ``torch.optim.adam.adam(fused=True)`` itself."""
    kernel = getattr(torch, PRIVATE_KERNEL, None)
    if kernel is not None:
        torch._foreach_add_(steps, 1)
        try:
            kernel(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, maximize=False, **hyper)
            return
        except TypeError:  # another signature: the public function knows this torch's
            torch._foreach_sub_(steps, 1)
    from torch.optim.adam import adam  # the function: building torch.optim's optimizers imports torch._dynamo

    adam(params, grads, exp_avgs, exp_avg_sqs, [], steps, fused=True, amsgrad=False, maximize=False, **hyper)


class Adam:
    """Adam without weight decay or AMSGrad, over parameter groups whose ``lr`` may change between steps."""

    def __init__(self, params: Iterable, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8):
        groups = list(params)
        if not groups or not isinstance(groups[0], dict):
            groups = [{"params": groups}]
        defaults = {"lr": lr, "betas": tuple(betas), "eps": eps, "weight_decay": 0.0}
        self.param_groups = [{**defaults, **group, "params": list(group["params"])} for group in groups]
        self.state: dict = {}  # per parameter: step, exp_avg, exp_avg_sq

    def zero_grad(self) -> None:
        """Drops the gradients (torch's ``set_to_none=True``)."""
        for group in self.param_groups:
            for p in group["params"]:
                p.grad = None

    def step(self) -> None:
        with torch.no_grad():
            for group in self.param_groups:
                params = [p for p in group["params"] if p.grad is not None]
                if not params:
                    continue
                states = [self._state_of(p) for p in params]
                beta1, beta2 = group["betas"]
                fused_adam_step(params, [p.grad for p in params], [s["exp_avg"] for s in states],
                                [s["exp_avg_sq"] for s in states], [s["step"] for s in states], lr=group["lr"],
                                beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"])

    def _state_of(self, p) -> dict:
        state = self.state.get(p)
        if state is None:  # as torch's fused Adam begins: a float32 step on the parameter's device
            state = self.state[p] = {"step": torch.zeros((), dtype=torch.float32, device=p.device),
                                     "exp_avg": torch.zeros_like(p), "exp_avg_sq": torch.zeros_like(p)}
        return state

    def _params(self) -> list:
        return [p for group in self.param_groups for p in group["params"]]

    def state_dict(self) -> dict:
        """torch.optim's layout: each parameter by its index over the groups, and the groups' settings."""
        index = {id(p): i for i, p in enumerate(self._params())}
        groups, start = [], 0
        for group in self.param_groups:
            groups.append({**{k: v for k, v in group.items() if k != "params"},
                           "params": list(range(start, start + len(group["params"])))})
            start += len(group["params"])
        return {"state": {index[id(p)]: dict(s) for p, s in self.state.items()}, "param_groups": groups}

    def load_state_dict(self, state_dict: dict) -> None:
        """A ``state_dict`` of this class or of torch.optim.Adam over the same parameters (torch's flags,
        which this class does not have, are ignored), copied to each parameter's device and dtype."""
        groups = state_dict["param_groups"]
        if len(groups) != len(self.param_groups) or any(
                len(saved["params"]) != len(group["params"]) for saved, group in zip(groups, self.param_groups)):
            raise ValueError("the optimizer state is over other parameter groups than this optimizer's")
        params = self._params()
        saved_index = [i for saved in groups for i in saved["params"]]
        by_index = dict(zip(saved_index, params))
        for saved, group in zip(groups, self.param_groups):
            group.update({k: (tuple(v) if k == "betas" else v) for k, v in saved.items()
                          if k in ("lr", "betas", "eps", "weight_decay")})
        self.state = {}
        for i, saved in state_dict["state"].items():
            p = by_index[int(i)]
            self.state[p] = {"step": saved["step"].to(device=p.device, dtype=torch.float32).reshape(()),
                             "exp_avg": saved["exp_avg"].to(device=p.device, dtype=p.dtype).clone(),
                             "exp_avg_sq": saved["exp_avg_sq"].to(device=p.device, dtype=p.dtype).clone()}
