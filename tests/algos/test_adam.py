"""zenrl's Adam (algos/adam.py) against torch.optim.Adam(fused=True): the same weights bit for bit, torch's
state dicts load into it, and it imports no torch._dynamo."""
import importlib
import io
import subprocess
import sys

import torch

from zenrl.algos import adam as adam_module
from zenrl.algos.adam import Adam


def _nets(seed: int = 0) -> tuple[torch.nn.Module, torch.nn.Module]:
    torch.manual_seed(seed)
    policy = torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3))
    critic = torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 1))
    return policy, critic


def _groups(policy, critic) -> list[dict]:
    return [{"params": policy.parameters(), "lr": 2e-3}, {"params": critic.parameters(), "lr": 5e-3}]


def _train(policy, critic, optimizer, steps: int, seed: int = 1, lrs=None) -> None:
    """``steps`` gradient steps on random data; ``lrs``: the first group's rate at each step (a schedule)."""
    generator = torch.Generator().manual_seed(seed)
    for k in range(steps):
        if lrs is not None:
            optimizer.param_groups[0]["lr"] = lrs[k]
        x = torch.randn(32, 6, generator=generator)
        loss = policy(x).logsumexp(-1).mean() + critic(x).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        if k == 2:
            critic[2].bias.grad = None  # a parameter without a gradient this step is left alone
        optimizer.step()


def _through_a_file(state: dict) -> dict:
    """``state`` saved and read back as a checkpoint is (torch.save, then weights_only loading)."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    return torch.load(buffer, weights_only=True)


def _weights(*nets) -> list[torch.Tensor]:
    return [p.detach().clone() for net in nets for p in net.parameters()]


def test_every_step_is_torchs_fused_adam_bit_for_bit():
    ours, theirs = _nets(), _nets()
    schedule = [2e-3 * (1 - k / 40) for k in range(40)]
    _train(*ours, Adam(_groups(*ours), eps=1e-5), 40, lrs=schedule)
    _train(*theirs, torch.optim.Adam(_groups(*theirs), eps=1e-5, fused=True), 40, lrs=schedule)
    for a, b in zip(_weights(*ours), _weights(*theirs)):
        assert torch.equal(a, b)
    assert not torch.equal(_weights(*ours)[0], _weights(*_nets())[0])  # it did train


def _calls_of_torchs_adam(monkeypatch) -> list[int]:
    """Counts the steps taken by torch.optim.adam.adam, the public function behind the private kernel."""
    module = importlib.import_module("torch.optim.adam")  # torch.optim's own name adam is not the module
    calls, adam = [], module.adam
    monkeypatch.setattr(module, "adam", lambda *args, **kwargs: calls.append(1) or adam(*args, **kwargs))
    return calls


def test_without_the_private_kernel_the_public_function_takes_the_same_steps(monkeypatch):
    private, public = _nets(), _nets()
    _train(*private, Adam(_groups(*private), eps=1e-5), 6)
    calls = _calls_of_torchs_adam(monkeypatch)
    monkeypatch.setattr(adam_module, "PRIVATE_KERNEL", "_no_such_kernel_")  # torch.optim.adam still has its own
    _train(*public, Adam(_groups(*public), eps=1e-5), 6)
    assert len(calls) == 6 * 2  # each step, each group
    for a, b in zip(_weights(*private), _weights(*public)):
        assert torch.equal(a, b)


def test_a_private_kernel_of_another_signature_gives_way_to_the_public_function(monkeypatch):
    private, public = _nets(), _nets()
    reference = Adam(_groups(*private))
    _train(*private, reference, 3)
    calls = _calls_of_torchs_adam(monkeypatch)

    def renamed_arguments(*args, lr, **kwargs):  # as a torch whose kernel took ``learning_rate`` would refuse lr
        raise TypeError("_fused_adam_() got an unexpected keyword argument 'lr'")

    optimizer = Adam(_groups(*public))
    monkeypatch.setattr(torch, "_renamed_fused_adam_", renamed_arguments, raising=False)
    monkeypatch.setattr(adam_module, "PRIVATE_KERNEL", "_renamed_fused_adam_")
    _train(*public, optimizer, 3)
    assert len(calls) == 3 * 2
    # each step counted once, though the refused call came after the count
    assert [float(s["step"]) for s in optimizer.state.values()] == [float(s["step"]) for s in reference.state.values()]
    for a, b in zip(_weights(*private), _weights(*public)):
        assert torch.equal(a, b)


def test_a_flat_parameter_list_takes_the_default_settings():
    policy, critic = _nets()
    optimizer = Adam(policy.parameters(), lr=1e-3)
    assert len(optimizer.param_groups) == 1
    assert optimizer.param_groups[0]["lr"] == 1e-3 and optimizer.param_groups[0]["betas"] == (0.9, 0.999)


def test_a_state_dict_of_torchs_adam_loads_and_training_goes_on_identically():
    """A checkpoint written with torch.optim.Adam loads, and training goes on exactly as torch's would have;
    so does one of this Adam's own."""
    for saved_by in (torch.optim.Adam, Adam):
        nets = _nets()
        before = saved_by(_groups(*nets), eps=1e-5, **({"fused": True} if saved_by is torch.optim.Adam else {}))
        _train(*nets, before, 10)
        continued = _nets(seed=9)
        for target, source in zip(continued, nets):
            target.load_state_dict(source.state_dict())
        after = Adam(_groups(*continued), eps=1e-5)
        after.load_state_dict(_through_a_file(before.state_dict()))
        _train(*nets, before, 10, seed=2)
        _train(*continued, after, 10, seed=2)
        for a, b in zip(_weights(*nets), _weights(*continued)):
            assert torch.equal(a, b), saved_by.__module__


def test_a_state_dict_of_other_groups_is_refused():
    policy, critic = _nets()
    saved = Adam(_groups(policy, critic)).state_dict()
    try:
        Adam(policy.parameters()).load_state_dict(saved)
    except ValueError as exc:
        assert "other parameter groups" in str(exc)
    else:
        raise AssertionError("a state over two groups loaded into one")


def test_building_and_stepping_it_imports_no_torch_dynamo():
    """torch.optim imports torch._dynamo (over a second of a learner's start-up); this Adam must not."""
    code = ("import sys, torch; from zenrl.algos.adam import Adam; net = torch.nn.Linear(3, 2); "
            "opt = Adam(net.parameters()); net(torch.ones(1, 3)).sum().backward(); opt.step(); "
            "opt.load_state_dict(opt.state_dict()); print('torch._dynamo' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def test_no_algorithm_imports_torch_dynamo_as_it_trains(tmp_path):
    """A learner's start-up waits for every import its training makes: none of the four pulls in torch's
    compiler."""
    code = ("import sys, zenrl\n"
            "for algo in ('dqn', 'reinforce', 'ac', 'ppo'):\n"
            f"    zenrl.train(algo=algo, steps=2048, mode='inprocess', run_dir=r'{tmp_path}/' + algo)\n"
            "print('torch._dynamo' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "False"
