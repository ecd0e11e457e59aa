"""A process's start: torch's compiler stack stays unimported through rpt's training, saving, loading and acting
(``rpt_cli.learners.backend.startup``), the fused Adam state rpt starts itself is the one ``Adam.step`` starts,
and SB3's own ``train()`` steps through rpt's fused call without a trace left on the optimiser."""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap

import pytest
import torch

from rpt_cli.learners.backend.adam import direct_optimizer_steps, fused_adam_state, optimizer_step

# Every algorithm trains past its first updates, is saved, loaded, and acts; an A2C and a PPO on SB3's own
# train(), and a PPO with torch's default Adam, whose step() imports the compiler stack (as it must).
SCRIPT = """
import sys
import numpy as np
from gymnasium import spaces
from rpt_cli.learners import A2CConfig, DQNConfig, Learner, PPOConfig, make_learner

obs_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
act_space = spaces.Discrete(3)
rng = np.random.default_rng(0)
configs = {{
    "ppo": PPOConfig(n_steps=32, batch_size=16, n_epochs=2),
    "a2c": A2CConfig(n_steps=16, minibatch_size=8),
    "dqn": DQNConfig(learning_starts=20, buffer_size=200, batch_size=8),
    "ddqn": DQNConfig(learning_starts=20, buffer_size=200, batch_size=8, double=True),
    "sb3-ppo": PPOConfig(n_steps=32, batch_size=16, n_epochs=2, fast_update=False),
    "torch-adam": PPOConfig(n_steps=32, batch_size=16, n_epochs=1, adam_impl="for-loop"),
}}
for name in {names}:
    algo = {{"sb3-ppo": "ppo", "torch-adam": "ppo"}}.get(name, name)
    learner = make_learner(algo, obs_space, act_space, seed=1, config=configs[name])
    updates = 0
    for _ in range(80):
        obs = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
        learner.act(obs, np.arange(2))
        nxt = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
        learner.record(rng.normal(size=2), nxt, [False, False], [False, False])
        updates += learner.maybe_update() is not None
    assert updates >= 2, (name, updates)
    path = learner.save(sys.argv[1] + "/" + name)
    Learner.load(path).predict(obs)
print("torch._dynamo" in sys.modules)
"""


def _run(names: list[str], tmp: str) -> str:
    script = SCRIPT.format(names=names)
    r = subprocess.run([sys.executable, "-c", script, tmp], capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_training_saving_and_acting_leave_the_compiler_stack_unimported(tmp_path: object) -> None:
    assert _run(["ppo", "a2c", "dqn", "ddqn", "sb3-ppo"], str(tmp_path)) == "False"
    # The check can fail: a learner on torch's own Adam.step imports it.
    assert _run(["torch-adam"], str(tmp_path)) == "True"


def _pair(**kwargs: object) -> tuple[torch.nn.Module, torch.optim.Adam, torch.nn.Module, torch.optim.Adam]:
    torch.manual_seed(3)
    net = torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.ReLU(), torch.nn.Linear(7, 2))
    twin = pickle.loads(pickle.dumps(net))
    opt = torch.optim.Adam(net.parameters(), **kwargs)  # type: ignore[arg-type]
    return net, opt, twin, torch.optim.Adam(twin.parameters(), **kwargs)  # type: ignore[arg-type]


def _backward(net: torch.nn.Module, x: torch.Tensor) -> None:
    for p in net.parameters():
        p.grad = None
    net(x).pow(2).sum().backward()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_started_state_is_adam_steps_state(dtype: torch.dtype) -> None:
    """The state rpt starts (before the first fused call) has Adam.step's entries, order, dtypes, devices and
    values, and the steps after it move the parameters by the same bits; the saved state dicts are equal."""
    net, opt, twin, twin_opt = _pair(fused=True, lr=1e-2)
    net.to(dtype)
    twin.to(dtype)
    gen = torch.Generator().manual_seed(0)
    for step in range(5):
        x = torch.randn(4, 5, generator=gen, dtype=dtype)
        _backward(net, x)
        opt.step()
        _backward(twin, x)
        optimizer_step(twin_opt)
        if step == 0:
            assert fused_adam_state(twin_opt) is not None
    ours, theirs = twin_opt.state_dict(), opt.state_dict()
    assert ours["param_groups"] == theirs["param_groups"]
    assert list(ours["state"]) == list(theirs["state"])
    for index, entries in theirs["state"].items():
        assert list(ours["state"][index]) == list(entries) == ["step", "exp_avg", "exp_avg_sq"]
        for key, value in entries.items():
            mine = ours["state"][index][key]
            assert (mine.dtype, mine.device, mine.shape) == (value.dtype, value.device, value.shape), key
            assert torch.equal(mine, value), (index, key)
    for a, b in zip(net.parameters(), twin.parameters(), strict=True):
        assert torch.equal(a, b)


def test_the_state_is_left_to_adam_step_where_it_must_start_it() -> None:
    """A parameter without a gradient (Adam.step skips it, and starts no state for it) and a non-fused Adam:
    rpt starts nothing and step() runs, with the same bits."""
    net, opt, twin, twin_opt = _pair(fused=True)
    x = torch.randn(3, 5)
    for model in (net, twin):
        _backward(model, x)
        model[2].bias.grad = None
    opt.step()
    optimizer_step(twin_opt)
    assert len(twin_opt.state) == len(opt.state) == 3
    for a, b in zip(net.parameters(), twin.parameters(), strict=True):
        assert torch.equal(a, b)
    net, opt, twin, twin_opt = _pair(foreach=True)
    _backward(twin, x)
    assert fused_adam_state(twin_opt) is None
    optimizer_step(twin_opt)
    assert len(twin_opt.state) == 4 and fused_adam_state(twin_opt) is None


def test_sb3_train_steps_through_the_fused_call_and_leaves_no_attribute() -> None:
    net, opt, twin, twin_opt = _pair(fused=True)
    x = torch.randn(3, 5)
    with direct_optimizer_steps(twin_opt):
        for _ in range(3):
            _backward(twin, x)
            twin_opt.step()
    for _ in range(3):
        _backward(net, x)
        opt.step()
    assert "step" not in vars(twin_opt)
    for a, b in zip(net.parameters(), twin.parameters(), strict=True):
        assert torch.equal(a, b)
    # Where the fused call does not apply, the class's step runs (not the instance's, which would recurse).
    _, _, other, other_opt = _pair()
    with direct_optimizer_steps(other_opt):
        _backward(other, x)
        other_opt.step()
    assert len(other_opt.state) == 4


def test_the_deferred_methods_hand_over_to_torch_once_dynamo_is_imported() -> None:
    """In a fresh process: rpt's learners set up torch's compile-disabled Optimizer methods; they run without the
    import; once torch._dynamo is imported, each call goes to torch's own wrapper, which caches its own."""
    script = textwrap.dedent(
        """
        import sys
        import torch
        import rpt_cli.learners
        from rpt_cli.learners.backend import startup
        deferred = {
            name for name, attr in vars(torch.optim.Optimizer).items()
            if hasattr(getattr(attr, "__wrapped__", None), startup._CACHE)
        }
        # The methods torch wraps (a torch that wraps them otherwise shows here).
        assert {"zero_grad", "state_dict", "load_state_dict", "add_param_group"} <= deferred, deferred
        fn = torch.optim.Optimizer.zero_grad.__wrapped__
        ours = getattr(fn, startup._CACHE)
        opt = torch.optim.Adam([torch.nn.Parameter(torch.ones(2))])
        opt.zero_grad()
        assert "torch._dynamo" not in sys.modules and getattr(fn, startup._CACHE) is ours
        import torch._dynamo
        opt.zero_grad()
        assert getattr(fn, startup._CACHE) is not ours
        print(startup.defer_dynamo())
        """
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "0"


# The commands that need no policy: the CLI's entry point in a fresh process, then which heavy packages it imported.
CLI_SCRIPT = """
import sys
from rpt_cli.cli import main
sys.argv = ["rpt", *sys.argv[1:]]
try:
    main()
except SystemExit:
    pass
print("imported:", sorted(m for m in ("torch", "stable_baselines3") if m in sys.modules), file=sys.stderr)
"""


def _imported(*args: str) -> str:
    r = subprocess.run([sys.executable, "-c", CLI_SCRIPT, *args], capture_output=True, text=True, timeout=120,
                       check=False)  # fmt: skip
    return r.stderr.strip().splitlines()[-1]


def _fake_run(folder: object) -> str:
    """A run folder as rpt show reads it (its files only), without training one."""
    from pathlib import Path

    run = Path(str(folder)) / "ippo_seed0"
    run.mkdir()
    (run / "config.toml").write_text('[train]\nmethod = "ippo"\nscenario = "simple_fleet_2q2o"\ntimesteps = 10\n')
    team = {"method": "ippo", "slots": ["drone_0"], "members": [{"name": "ppo_drone_0", "algo": "ppo",
            "trained": True, "slots": [0]}], "pools": [["ppo_drone_0"]], "targets": ["ppo_drone_0"]}  # fmt: skip
    (run / "team.json").write_text(__import__("json").dumps(team))
    return str(run)


@pytest.mark.parametrize(
    "args",
    [["--help"], ["--version"], ["train", "--help"], ["eval", "--help"], ["zsc", "--help"], ["show", "RUN"],
     ["render", "RUN", "--out", "MISSING"]],  # a bad --out is refused before the policies load
)  # fmt: skip
def test_commands_that_need_no_policy_import_no_torch(args: list[str], tmp_path: object) -> None:
    missing = f"{tmp_path}/nope/x.gif"
    args = [_fake_run(tmp_path) if a == "RUN" else missing if a == "MISSING" else a for a in args]
    assert _imported(*args) == "imported: []"


def test_the_import_check_can_fail() -> None:
    """A command that loads policies does import torch (rpt eval of a missing run stops after its settings)."""
    assert "'torch'" in _imported("eval", "no-such-run")


def test_an_evaluation_imports_no_scipy_stats() -> None:
    """The statistics an evaluation prints and records (``rpt_cli.stats.summarize``) need only scipy.special:
    scipy.stats, dearer to import than the rest of them, loads on the first call that needs it (the report's)."""
    script = (
        "import sys, numpy as np\n"
        "import rpt_cli.evaluate\n"
        "from rpt_cli.stats import summarize, welch_test\n"
        "s = summarize([np.arange(30.0)])\n"
        "print('scipy.stats' in sys.modules, s.ci_low < s.mean < s.ci_high)\n"
        "welch_test(np.arange(5.0), np.arange(6.0) + 1)\n"
        "print('scipy.stats' in sys.modules)\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "True", "True"]  # and a test that needs scipy.stats does import it
