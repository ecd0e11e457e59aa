"""The C++ steps run only where they have shown that they give the bits of the update written in Python, on the
code as it is (``rpt_cli/learners/backend/proof.py``).

The edits a researcher makes are made here as they would make them: in a copy of the tree, in the file. Each is then
trained twice in a fresh process, by default (the C++ steps built) and with ``RPT_NATIVE=0`` (autograd only): the two
must give the same bits, bits that differ from the unedited tree's, with no call into the C++ update. A loss replaced
at run time trains in this process and is refused where worker processes would train without it.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from native_steps import cpp_steps

from rpt_cli.errors import RptError
from rpt_cli.learners import DQNConfig, PPOConfig, dqn, make_learner, ppo
from rpt_cli.learners.backend import native, ppo_steps, proof

ROOT = Path(__file__).resolve().parents[1]
OBS = gym.spaces.Box(-5.0, 5.0, (7,), np.float32)
ACTIONS = gym.spaces.Discrete(5)

# The run each edit is trained by: a learner of the paper's config but for smaller networks and rollouts (and DQN's
# schedules shortened so that it learns within a few hundred transitions), fed seeded transitions four at a time:
# five PPO updates (the last four can take the C++ steps), a thousand DQN transitions. It prints the
# SHA-256 of every parameter and optimiser state tensor after, and how many C++ updates it called.
RUN = """
import hashlib, json, sys, warnings
import numpy as np, gymnasium as gym, torch
from rpt_cli.learners import DQNConfig, PPOConfig, make_learner
from rpt_cli.learners.backend import native

algo = sys.argv[1]
calls = [0]
ext = native.module()
if ext is not None:
    class Counting:
        def __getattr__(self, name):
            if name in ("ppo_update", "dqn_update"):
                calls[0] += 1
            return getattr(ext, name)
    native._MODULE = Counting()
cfg = (PPOConfig(n_steps=256, batch_size=64, net_arch=(64, 64)) if algo == "ppo"
       else DQNConfig(learning_starts=200, random_steps=50, buffer_size=1000, net_arch=(64, 64)))
learner = make_learner(algo, gym.spaces.Box(-5.0, 5.0, (7,), np.float32), gym.spaces.Discrete(5), seed=3, config=cfg)
rng = np.random.default_rng(0)
with warnings.catch_warnings(record=True) as said:
    warnings.simplefilter("always")
    for _ in range(5 * 256 // 4 if algo == "ppo" else 300):
        obs = rng.normal(size=(4, 7)).astype(np.float32)
        learner.act(obs, np.arange(4))
        learner.record(rng.normal(size=4), obs + 0.1, rng.random(4) < 0.05, np.zeros(4, bool))
        learner.maybe_update()
policy = learner.model.policy
digest = hashlib.sha256()
for t in [*policy.state_dict().values(), *(v for s in policy.optimizer.state.values() for v in s.values())]:
    digest.update(t.detach().contiguous().numpy().tobytes())
print(json.dumps({"digest": digest.hexdigest(), "cpp_calls": calls[0],
                  "warnings": [str(w.message) for w in said if issubclass(w.category, RuntimeWarning)]}))
"""

# Per edit: the algorithm it trains, the file, the text replaced and its replacement, as a researcher writes it.
EDITS: dict[str, tuple[str, str, str, str]] = {
    "advantage epsilon": ("ppo", "ppo.py", "ADVANTAGE_STD_EPS = 1e-8", "ADVANTAGE_STD_EPS = 1e-1"),
    "DQN loss scaled": (
        "dqn",
        "dqn.py",
        "value = q_loss(current, target, loss)",
        "value = q_loss(current, target, loss) * (1 + 1e-3)",
    ),
    "auxiliary PPO loss": (
        "ppo",
        "ppo.py",
        "        return ppo_loss(dist.log_prob, dist.entropy, values.flatten(), old_log_prob, advantages, "
        "returns, cfg)\n",
        "        out = ppo_loss(dist.log_prob, dist.entropy, values.flatten(), old_log_prob, advantages, "
        "returns, cfg)\n        return out._replace(loss=out.loss + 1e-3 * raw.pow(2).mean())\n",
    ),
    "KL early stopping": (
        "ppo",
        "ppo.py",
        "            for start in range(0, n, cfg.batch_size):\n",
        "            for start in range(0, n, cfg.batch_size):\n"
        "                if metric_rows and float(metric_rows[-1][3]) > 2e-6:\n                    break\n",
    ),
    "gradient-clip norm": (
        "ppo",
        "ppo.py",
        "torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)\n                optimizer_step",
        "torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.05)\n                optimizer_step",
    ),
}


def _tree(tmp: Path, edit: str | None) -> Path:
    """A copy of rpt_cli (without caches) under ``tmp``, with ``edit`` made in it."""
    copy = tmp / "tree"
    shutil.copytree(ROOT / "rpt_cli", copy / "rpt_cli", ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    if edit is not None:
        _, name, old, new = EDITS[edit]
        path = copy / "rpt_cli" / "learners" / name
        text = path.read_text()
        assert text.count(old) == 1, (edit, old)
        edited = text.replace(old, new)
        # Still the same module shape: the edit is a few lines of Python a researcher would write.
        ast.parse(edited)
        path.write_text(edited)
    return copy


def _train(tree: Path, algo: str, native_on: bool) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree), "RPT_NATIVE": "1" if native_on else "0"}
    done = subprocess.run([sys.executable, "-c", RUN, algo], capture_output=True, text=True, env=env, cwd=tree)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def unedited(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The unedited tree's default runs, per algorithm."""
    cpp_steps()
    tree = _tree(tmp_path_factory.mktemp("unedited"), None)
    return {algo: _train(tree, algo, native_on=True) for algo in ("ppo", "dqn")}


@pytest.mark.parametrize("edit", list(EDITS))
def test_an_edit_anywhere_in_the_update_is_what_trains(
    edit: str, unedited: dict[str, dict[str, Any]], tmp_path: Path
) -> None:
    """Default run of the edited tree == its autograd-only run != the unedited run; no C++ update was called, and
    one warning named what changed. The unedited run did take the C++ steps."""
    algo = EDITS[edit][0]
    tree = _tree(tmp_path, edit)
    default, autograd = _train(tree, algo, native_on=True), _train(tree, algo, native_on=False)
    assert default["digest"] == autograd["digest"]
    assert default["digest"] != unedited[algo]["digest"]
    assert default["cpp_calls"] == 0 and unedited[algo]["cpp_calls"] > 0
    assert not unedited[algo]["warnings"]
    assert (
        len(default["warnings"]) == 1 and "differs from what the C++ steps were written for" in default["warnings"][0]
    )


def test_the_unedited_tree_trains_the_same_bits_either_way(unedited: dict[str, dict[str, Any]], tmp_path: Path) -> None:
    """The positive control of the edits above: on the code as it is, the C++ steps and autograd agree."""
    tree = _tree(tmp_path, None)
    for algo in ("ppo", "dqn"):
        assert _train(tree, algo, native_on=False)["digest"] == unedited[algo]["digest"]


# ------------------------------------------------------------------------------------------- in this process


def _feed(learner: Any, rng: np.random.Generator, updates: int) -> None:
    done = 0
    while done < updates:
        obs = rng.normal(size=(4, 7)).astype(np.float32)
        learner.act(obs, np.arange(4))
        learner.record(rng.normal(size=4), obs + 0.1, rng.random(4) < 0.05, np.zeros(4, bool))
        done += learner.maybe_update() is not None


def _small(algo: str) -> Any:
    cfg: Any = (
        PPOConfig(n_steps=128, batch_size=32, net_arch=(32, 32))
        if algo == "ppo"
        else DQNConfig(learning_starts=100, random_steps=10, buffer_size=500, net_arch=(32, 32), double=algo == "ddqn")
    )
    return make_learner(algo, OBS, ACTIONS, seed=0, config=cfg)


def _weights(learner: Any) -> list[torch.Tensor]:
    return [p.detach().clone() for p in learner.model.policy.parameters()]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x.view(torch.int32), y.view(torch.int32)) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("algo", ["ppo", "dqn", "ddqn"])
def test_a_loss_replaced_at_run_time_trains(algo: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A function put in place of a loss trains (other weights than the unedited run's, the weights of the same
    replacement with the C++ steps off), with one warning naming it."""
    cpp_steps()
    name = "ppo_loss" if algo == "ppo" else "q_loss"
    module = ppo if algo == "ppo" else dqn
    original = getattr(module, name)

    def scaled(*args: Any, **kwargs: Any) -> Any:
        out = original(*args, **kwargs)
        return out._replace(loss=out.loss * 1.5) if algo == "ppo" else out * 1.5

    runs = {}
    for label, replace, mode in [("plain", False, "auto"), ("edited", True, "auto"), ("autograd", True, "off")]:
        with monkeypatch.context() as m:
            m.setattr(proof, "_WARNED", set())
            if replace:
                m.setattr(module, name, scaled)
            proof.set_mode(mode)
            try:
                with warnings.catch_warnings(record=True) as said:
                    warnings.simplefilter("always")
                    learner = _small(algo)
                    _feed(learner, np.random.default_rng(0), 4)
            finally:
                proof.set_mode("auto")
        runs[label] = _weights(learner)
        messages = [str(w.message) for w in said if issubclass(w.category, RuntimeWarning)]
        assert len(messages) == (label == "edited"), messages
        if label == "edited":
            assert f"rpt_cli.learners.{module.__name__.split('.')[-1]}.{name}" in messages[0]
        else:
            assert learner._fast_path.proven is (True if mode == "auto" else None)
    assert _same(runs["edited"], runs["autograd"]) and not _same(runs["edited"], runs["plain"])


def test_an_override_on_the_learner_or_a_subclass_turns_the_cpp_steps_off() -> None:
    cpp_steps()
    learner = _small("ppo")
    assert proof.update_code(learner, "ppo") == proof.written_for()["ppo"]
    original = type(learner)._minibatch_loss
    learner._minibatch_loss = lambda *a: original(learner, *a)  # type: ignore[method-assign]
    assert "self._minibatch_loss" in proof.changed(proof.update_code(learner, "ppo"), proof.written_for()["ppo"])

    class Mine(type(_small("dqn"))):  # type: ignore[misc]
        def _blend_target(self) -> None:
            super()._blend_target()

    mine = Mine(OBS, ACTIONS, seed=0, config=DQNConfig())
    assert proof.changed(proof.update_code(mine, "dqn"), proof.written_for()["dqn"]) == ["self._blend_target"]


def test_a_cpp_step_that_differs_is_caught_by_the_proof(monkeypatch: pytest.MonkeyPatch) -> None:
    """The proof, not the fingerprints: C++ steps whose result is one ulp off (as another torch could make them) at
    the learner's first update that could take them leave it on autograd, the same weights as a run with them off,
    with one warning naming the learner and the first tensor that differs."""
    cpp_steps()
    learner = _small("ppo")
    real = ppo_steps.epochs

    def off_by_an_ulp(policy: Any, *args: Any) -> Any:
        run = real(policy, *args)
        if run is None:
            return None

        def wrong() -> Any:
            rows, norms = run()
            with torch.no_grad():
                weight = next(policy.parameters())
                weight[0, 0] = torch.nextafter(weight[0, 0], torch.tensor(np.inf))
            return rows, norms

        return wrong

    monkeypatch.setattr(proof, "_WARNED", set())
    monkeypatch.setattr(proof, "written_for", lambda: {"ppo": proof.update_code(learner, "ppo")})
    monkeypatch.setattr(ppo_steps, "epochs", off_by_an_ulp)
    with pytest.warns(RuntimeWarning, match=r"ppo learner: the C\+\+ PPO steps and autograd differ .*parameter"):
        _feed(learner, np.random.default_rng(0), 4)
    assert learner._fast_path.proven is False
    proof.set_mode("off")
    try:
        plain = _small("ppo")
        _feed(plain, np.random.default_rng(0), 4)
    finally:
        proof.set_mode("auto")
    assert _same(_weights(learner), _weights(plain))


def test_the_fingerprints_are_those_of_the_code() -> None:
    """``written_for.json`` describes the reference updates as they are: a change to one in rpt itself comes with the
    same change to ``csrc/dense_steps.cpp`` and the file written anew (``proof.main()``). Docstrings, comments and
    layout are not the code."""
    for algo in ("ppo", "dqn"):
        assert proof.update_code(_small(algo), algo) == proof.written_for()[algo]
    fn = dqn.q_loss
    import inspect
    import textwrap

    source = textwrap.dedent(inspect.getsource(fn))
    reformatted = source.replace('"""', '"""Another docstring. ', 1).replace("    return", "    # a note\n    return")
    namespace = dict(vars(dqn))
    path = Path(native.cache_dir().parent / "reformatted_q_loss.py")
    try:
        path.write_text(reformatted)
        exec(compile(reformatted, str(path), "exec"), namespace)
        assert proof.source_digest(namespace["q_loss"]) == proof.source_digest(fn)
    finally:
        path.unlink(missing_ok=True)


def test_a_loss_replaced_at_run_time_is_refused_where_workers_would_train() -> None:
    """Worker processes import rpt's files afresh: a run that would train the replacement in this process and the
    files' loss in its workers is refused in one line, before any worker builds a learner."""
    from rpt_cli.learners.backend.remote import LearnerPool, refuse_replaced
    from rpt_cli.learners.ppo import PPOLearner

    refuse_replaced("ppo")  # nothing replaced: no word
    original = ppo.ppo_loss
    try:
        ppo.ppo_loss = lambda *a, **k: original(*a, **k)
        with pytest.raises(RptError) as info:
            refuse_replaced("ppo")
        refuse_replaced("dqn")  # DQN's update reads no PPO loss
        replaced_method = PPOLearner._minibatch_loss
        PPOLearner._minibatch_loss = lambda self, *a: replaced_method(self, *a)  # type: ignore[method-assign]
        try:
            with pytest.raises(RptError, match=r"self\._minibatch_loss"):
                refuse_replaced("ppo")
        finally:
            PPOLearner._minibatch_loss = replaced_method  # type: ignore[method-assign]
        with LearnerPool(1) as pool, pytest.raises(RptError):
            pool.make("ppo", OBS, ACTIONS, seed=0)
    finally:
        ppo.ppo_loss = original
    message = str(info.value)
    assert "\n" not in message and "rpt_cli.learners.ppo.ppo_loss" in message and "--learner-processes 0" in message


def _small_config(tmp_path: Path) -> Path:
    from conftest import SMALL

    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def test_rpt_train_refuses_a_replaced_loss_with_learner_processes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The same refusal from the command line, in one line with a non-zero exit, and no run folder written."""
    from conftest import rpt_in_process

    original = ppo.ppo_loss
    out = tmp_path / "run"
    try:
        ppo.ppo_loss = lambda *a, **k: original(*a, **k)
        args = ["--method", "ippo", "--timesteps", "256", "--num-envs", "2", "--config", str(_small_config(tmp_path))]
        code, _, err = rpt_in_process(capsys, "train", *args, "--learner-processes", "1", "--out", str(out),
                                      "--no-progress")  # fmt: skip
    finally:
        ppo.ppo_loss = original
    assert code != 0 and "replaced at run time" in err and len(err.strip().splitlines()) == 1, err
    assert not (out / "config.toml").exists()


def test_fast_path_off_trains_the_same_bits_and_rpt_show_says_which(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--fast-path off``: every update through autograd, the same learners as the default run's; config.toml
    records it (the default writes nothing, so the runs of before read the same) and ``rpt show`` names it."""
    from conftest import rpt_in_process

    from rpt_cli.samebits import compare_runs

    cpp_steps()
    small = _small_config(tmp_path)
    runs = {}
    for mode in ("auto", "off"):
        runs[mode] = tmp_path / mode
        args = ["--method", "ippo", "--timesteps", "640", "--num-envs", "2", "--config", str(small)]
        code, _, err = rpt_in_process(capsys, "train", *args, "--fast-path", mode, "--out", str(runs[mode]),
                                      "--learner-processes", "0", "--no-progress")  # fmt: skip
        assert code == 0, err
    assert "fast_path =" not in (runs["auto"] / "config.toml").read_text()
    assert 'fast_path = "off"' in (runs["off"] / "config.toml").read_text()
    assert compare_runs(runs["auto"], runs["off"])["equal"]
    code, shown, _ = rpt_in_process(capsys, "show", str(runs["off"]))
    assert code == 0 and "fast path   off (every update through autograd)" in shown
    code, _, err = rpt_in_process(capsys, "train", "--fast-path", "fast", "--out", str(tmp_path / "bad"))
    assert code != 0 and "fast_path must be auto or off" in err and len(err.strip().splitlines()) == 1
