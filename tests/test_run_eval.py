"""Measuring a trained run: the actor of a checkpoint (every method's), on seeded episodes."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from test_training import TINY, cfg_with

from torchrl_sherpa.checkpoint import load_checkpoint
from torchrl_sherpa.metrics import mcnemar_exact
from torchrl_sherpa.envs import make_env
from torchrl_sherpa.training import evaluate_run, load_actor, train

ROOT = Path(__file__).resolve().parents[1]


def _first_weight(actor) -> torch.Tensor:
    return next(p for n, p in actor.named_parameters() if n.endswith("weight"))


def _loaded_from(ckpt: Path, actor) -> bool:
    """The actor's first weight matrix is one of the checkpoint's loss tensors, bit for bit."""
    w = _first_weight(actor)
    return any(t.shape == w.shape and torch.equal(t, w) for t in load_checkpoint(ckpt)["parts"]["loss"].values())


def test_evaluate_run_plays_the_checkpoint_actor_and_the_heuristic(tiny_sweep):
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    r = evaluate_run(run, episodes=3, num_envs=2, heuristic=True)
    assert r["task"] == "FetchReach-v4" and r["method"] == r["label"] == "sherpa" and r["frames"] == 200
    assert r["episodes"] == 4 and Path(r["checkpoint"]).name.endswith("200")  # rounded up to 2 rounds of 2
    assert 0.0 <= r["success"] <= 1.0 and r["ci95"][0] <= r["success"] <= r["ci95"][1]
    assert r["heuristic"]["success"] == 1.0 and r["heuristic"]["episodes"] == 4
    # the heuristic's milestones on both players' episodes: FetchReach's one, "gripper at goal",
    # is reached in every episode the heuristic solves, and in at least every one the actor does
    assert r["milestone_names"] == r["heuristic"]["milestone_names"] == ["gripper_at_goal"]
    assert r["heuristic"]["milestones_reached"] == [1.0] and r["milestones_reached"][0] >= r["success"]
    env = make_env("FetchReach-v4")
    actor, frames = load_actor(run, env)
    assert frames == 200 and _loaded_from(Path(r["checkpoint"]), actor)
    fresh, _ = load_actor(run, env)
    assert torch.equal(_first_weight(fresh), _first_weight(actor))  # deterministic load


def test_evaluate_run_outcomes_pair_the_actor_and_the_heuristic_episode_by_episode(tiny_sweep):
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    plain = evaluate_run(run, episodes=4, num_envs=2, heuristic=True)
    r = evaluate_run(run, episodes=4, num_envs=2, heuristic=True, outcomes=True)
    # the same episodes, the same rates as without outcomes
    assert r["success"] == plain["success"] and r["heuristic"]["success"] == plain["heuristic"]["success"]
    o, h = r["outcomes"], r["heuristic"]["outcomes"]
    assert o["gamma"] == h["gamma"] == 0.95  # the run's optim.gamma
    assert o["episodes"] == h["episodes"] == 4 and o["success"] == r["success"]
    assert all(len(v) == 4 for v in o["per_episode"].values())
    assert sum(o["per_episode"]["success"]) == round(4 * r["success"])
    p = r["paired"]
    assert p["both"] + p["actor_only"] + p["heuristic_only"] + p["neither"] == 4
    assert p["mcnemar_p"] == mcnemar_exact(p["actor_only"], p["heuristic_only"])
    assert p["both"] + p["actor_only"] == round(4 * r["success"])
    assert p["both"] + p["heuristic_only"] == round(4 * r["heuristic"]["success"]) == 4
    # FetchReach ends at the time limit: every episode is 50 steps long
    assert set(o["per_episode"]["steps"]) == {50}
    # the pairs are the same episodes: each starts with the same goal for both, and 4 distinct goals
    starts = o["per_episode"]["goal_distance_start"]
    assert starts == h["per_episode"]["goal_distance_start"] and len(set(starts)) == 4
    assert evaluate_run(run, episodes=2, num_envs=2, outcomes=True, gamma=0.5)["outcomes"]["gamma"] == 0.5


def test_a_heuristic_cache_replays_the_same_paired_result_without_playing_the_heuristic(tiny_sweep, tmp_path, monkeypatch):
    import torchrl_sherpa.training.run_eval as run_eval

    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    first = evaluate_run(run, episodes=4, num_envs=2, heuristic=True, heuristic_cache=tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("FetchReach-v4_superior_seed0_4ep_2envs_g0.95_*.json"))) == 1

    def played(*args, **kwargs):
        raise AssertionError("the heuristic was played again")

    monkeypatch.setattr(run_eval, "evaluate_heuristic", played)
    again = evaluate_run(run, episodes=4, num_envs=2, heuristic=True, heuristic_cache=tmp_path / "cache")
    assert again["paired"] == first["paired"] and again["heuristic"]["success"] == first["heuristic"]["success"]
    with pytest.raises(AssertionError, match="played again"):  # another seed: other episodes, a miss
        evaluate_run(run, episodes=4, num_envs=2, seed=1, heuristic=True, heuristic_cache=tmp_path / "cache")
    key = run_eval.heuristic_cache_key
    assert key("FetchReach-v4", "superior", None, 0, 4, 2, 0.95) != key("FetchReach-v4", "inferior", None, 0, 4, 2, 0.95)


def test_the_heuristic_cache_key_hashes_the_evaluation_module_itself(monkeypatch):
    # ``evaluate`` is wrapped by ``torch.no_grad()``, whose code lives in torch: the key must read
    # the evaluation module's own file, so that a change to what an episode's outcomes hold is a miss
    import torchrl_sherpa.evaluation as evaluation
    import torchrl_sherpa.training.run_eval as run_eval

    files = run_eval._keyed_files("FetchReach-v4", "superior", None, 0)
    assert Path(evaluation.__file__).resolve() in {f.resolve() for f in files}
    package = Path(evaluation.__file__).resolve().parent
    assert all(package in f.resolve().parents for f in files), files
    before = run_eval.heuristic_cache_key("FetchReach-v4", "superior", None, 0, 4, 2, 0.95)
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: real(self) + (b"#" if self.name == "evaluation.py" else b""))
    assert run_eval.heuristic_cache_key("FetchReach-v4", "superior", None, 0, 4, 2, 0.95) != before


@pytest.mark.parametrize("changed", ["make.py", "long_horizon.py", "metrics.py", "run_eval.py"])
def test_the_heuristic_cache_key_hashes_the_tasks_and_the_measuring_code(monkeypatch, changed):
    # a task's episode length, success reader or simulator (the envs package), the cached
    # interval (metrics) and the cache's own reading: a change to any of them is a miss
    import torchrl_sherpa.training.run_eval as run_eval

    before = run_eval.heuristic_cache_key("FetchReach-v4", "superior", None, 0, 4, 2, 0.95)
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: real(self) + (b"#" if self.name == changed else b""))
    assert run_eval.heuristic_cache_key("FetchReach-v4", "superior", None, 0, 4, 2, 0.95) != before


def test_the_heuristic_cache_key_tells_discounts_apart_to_the_last_digit():
    import torchrl_sherpa.training.run_eval as run_eval

    key = run_eval.heuristic_cache_key
    assert key("FetchReach-v4", "superior", None, 0, 4, 2, 0.9999995) != key("FetchReach-v4", "superior", None, 0, 4, 2, 1.0)
    assert "_g0.95_" in key("FetchReach-v4", "superior", None, 0, 4, 2, 0.95)


def test_a_cached_heuristic_on_other_episodes_names_its_cache_file(tiny_sweep, tmp_path):
    import torchrl_sherpa.training.run_eval as run_eval

    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    evaluate_run(run, episodes=4, num_envs=2, heuristic=True, heuristic_cache=tmp_path)
    (entry,) = tmp_path.glob("*.json")
    h = json.loads(entry.read_text())
    h["outcomes"]["per_episode"]["goal_distance_start"][1] += 0.01  # as if the task had changed since
    entry.write_text(json.dumps(h))
    with pytest.raises(RuntimeError, match=f"episode 1 is not the same.*cache file {entry}: delete it"):
        evaluate_run(run, episodes=4, num_envs=2, heuristic=True, heuristic_cache=tmp_path)
    assert run_eval.heuristic_cache_key  # the entry's name is the key's


def test_load_actor_refuses_another_runs_checkpoint(tiny_sweep):
    from torchrl_sherpa.checkpoint import CheckpointError

    runs = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior"
    other = sorted((runs / "seed1" / "checkpoints").glob("ckpt_*"))[-1]
    with pytest.raises(CheckpointError, match=r"written by a run with seed=1, but this run has seed=0"):
        evaluate_run(runs / "seed0", episodes=1, num_envs=1, checkpoint=other)
    with pytest.raises(CheckpointError, match="seed=1, but this run has seed=0"):
        load_actor(runs / "seed0", make_env("FetchReach-v4"), checkpoint=other)


def test_evaluate_run_names_a_bad_seed_device_or_gamma(tiny_sweep):
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    for kwargs, match in (({"seed": -1}, "seed=-1: the evaluation env's seed must be an integer >= 0"),
                          ({"seed": 1.5}, "seed=1.5"),
                          ({"device": "gpu0"}, "device='gpu0' is no device"),
                          ({"gamma": "abc"}, "gamma='abc': the outcomes' discount must be a number in"),
                          ({"gamma": True}, "gamma=True"), ({"gamma": 1.5}, "gamma=1.5")):
        with pytest.raises(ValueError, match=match):
            evaluate_run(run, episodes=1, num_envs=1, **kwargs)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device='cuda': CUDA is not available here"):
            evaluate_run(run, episodes=1, num_envs=1, device="cuda")
    assert evaluate_run(run, episodes=1, num_envs=1, device="auto")["episodes"] == 1


def test_write_eval_keeps_a_fuller_evaluation_and_names_other_env_counts(tmp_path):
    from torchrl_sherpa.training import RunDir

    rd = RunDir(tmp_path)
    full = {"frames": 200, "episodes": 4, "seed": 0, "num_envs": 10, "success": 0.5, "heuristic": {},
            "paired": {}, "outcomes": {"per_episode": {}}}
    assert rd.write_eval(full) == tmp_path / "eval_200frames_4ep_seed0.json"
    quick = {k: v for k, v in full.items() if k not in ("heuristic", "paired", "outcomes")}
    kept = rd.write_eval({**quick, "success": 0.75})
    assert kept.parent == tmp_path and kept.name.startswith("eval_200frames_4ep_seed0.2") and kept.suffix == ".json"
    assert json.loads((tmp_path / "eval_200frames_4ep_seed0.json").read_text())["success"] == 0.5
    assert json.loads(kept.read_text())["success"] == 0.75
    rd.write_eval({**full, "success": 0.25})  # as full as the one there: replaces it
    assert json.loads((tmp_path / "eval_200frames_4ep_seed0.json").read_text())["success"] == 0.25
    assert rd.write_eval({**full, "num_envs": 20}).name == "eval_200frames_4ep_seed0_20envs.json"
    assert not list(tmp_path.glob("*.tmp"))  # written through a temporary file, replaced at once


def test_evaluate_run_refuses_to_pair_episodes_that_are_not_the_same(tiny_sweep, monkeypatch):
    import torchrl_sherpa.training.run_eval as run_eval

    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    real = run_eval.evaluate_heuristic

    def other_episodes(*args, **kwargs):  # the heuristic's episodes, with episode 2 another one
        h = real(*args, **kwargs)
        h["outcomes"]["per_episode"]["goal_distance_start"][2] += 0.01
        return h

    monkeypatch.setattr(run_eval, "evaluate_heuristic", other_episodes)
    with pytest.raises(RuntimeError, match="episode 2 is not the same"):
        evaluate_run(run, episodes=4, num_envs=2, heuristic=True)


def test_panda_episodes_pair_across_rounds_although_they_end_on_success():
    # panda-gym ends an episode on success: the heuristic's episodes end early in some envs, a
    # standing policy's never; both must still play the same episodes in every round
    from tensordict.nn import TensorDictModule
    from torchrl.envs.utils import ExplorationType

    from torchrl_sherpa.evaluation import evaluate
    from torchrl_sherpa.heuristics import make_heuristic

    def starts(policy):
        env = make_env("PandaPush-v3", num_envs=2, seed=0)
        try:
            ev = evaluate(env, policy, 6, 50, ExplorationType.RANDOM)
        finally:
            env.close()
        return ev.outcomes["goal_distance_start"], ev.outcomes["steps"]

    stand = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 3), in_keys=["observation"], out_keys=["action"])
    h_starts, h_steps = starts(make_heuristic("PandaPush-v3"))
    s_starts, s_steps = starts(stand)
    assert bool((h_steps < 50).any()) and bool((s_steps == 50).all())  # the heuristic's episodes did end early
    assert torch.equal(h_starts, s_starts) and len(set(h_starts.tolist())) == 6


@pytest.mark.parametrize("method", ["method=td3_her", "method=rlingua", "method=rlingua rlingua.base=sac",
                                    "+preset=qbc"])
def test_load_actor_of_td3_and_imitation_wrapped_runs(tmp_path, method):
    # a SAC loss inside the imitation wrapper registers its target entropy on first use: a fresh
    # wrapper must too before it loads a trained one's state (rlingua on SAC, sherpa@qbc)
    train(cfg_with(*TINY, *method.split()), tmp_path)
    env = make_env("FetchReach-v4")
    actor, frames = load_actor(tmp_path, env)
    ckpt = sorted((tmp_path / "checkpoints").glob("ckpt_*"))[-1]
    assert frames == 200 and _loaded_from(ckpt, actor)
    assert actor(env.reset())["action"].shape == (4,)
    r = evaluate_run(tmp_path, episodes=1, num_envs=1)
    label = "sherpa@qbc" if method == "+preset=qbc" else method.split()[0].removeprefix("method=")
    assert r["episodes"] == 1 and r["label"] == label  # the run's label, a preset with it


def test_evaluate_run_refuses_what_it_cannot_measure(tiny_sweep, tmp_path):
    with pytest.raises(ValueError, match="method=heuristic"):
        evaluate_run(tiny_sweep / "FetchReach-v4" / "heuristic" / "superior" / "seed0", episodes=1)
    with pytest.raises(FileNotFoundError, match="no config.yaml"):
        evaluate_run(tmp_path, episodes=1)
    shutil.copy(tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed0" / "config.yaml", tmp_path)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        evaluate_run(tmp_path, episodes=1)
    with pytest.raises(FileNotFoundError, match=r"checkpoint='.*ckpt_9': not a checkpoint directory .*newest: none"):
        evaluate_run(tmp_path, episodes=1, checkpoint=tmp_path / "checkpoints" / "ckpt_9")
    for bad, match in ((0, "episodes=0: must be an integer >= 1"), ("abc", "episodes='abc': must be an integer"),
                       (True, "episodes=True")):
        with pytest.raises(ValueError, match=match):
            evaluate_run(tmp_path, episodes=bad)
    with pytest.raises(ValueError, match="num_envs=2.5"):
        evaluate_run(tmp_path, episodes=4, num_envs=2.5)


def test_eval_run_cli_writes_json(tiny_sweep, tmp_path):
    run = tiny_sweep / "FetchReach-v4" / "sherpa" / "superior" / "seed1"
    out = tmp_path / "eval.json"
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "eval_run.py"), f"run={run}", "episodes=2",
                           "num_envs=1", "heuristic=true", "outcomes=true", f"out={out}"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(out.read_text())
    assert r["episodes"] == 2 and r["heuristic"]["episodes"] == 2 and "wall_time_s" in r
    assert r["outcomes"]["episodes"] == 2 and sum(r["paired"][k] for k in ("both", "actor_only", "heuristic_only", "neither")) == 2
    assert "FetchReach-v4 sherpa actor at 200 frames" in proc.stdout and "heuristic (superior)" in proc.stdout
    assert "mean discounted return (gamma 0.95)" in proc.stdout and "same episodes: both" in proc.stdout
    assert proc.stdout.count("milestones reached: gripper_at_goal ") == 2  # the actor's line and the heuristic's
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "eval_run.py"), f"run={tmp_path}"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "no config.yaml" in proc.stderr
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "eval_run.py"), f"run={run}",
                           f"checkpoint={tmp_path / 'nope'}", "episodes=2"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "not a checkpoint directory" in proc.stderr and "ckpt_000000000200" in proc.stderr
    bad = shutil.copytree(run / "checkpoints" / "ckpt_000000000200", tmp_path / "ckpt_truncated")
    data = (bad / "state.pt").read_bytes()
    (bad / "state.pt").write_bytes(data[: len(data) // 2])
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "eval_run.py"), f"run={run}", f"checkpoint={bad}",
                           "episodes=2", "num_envs=1"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "eval_run: " in proc.stderr and "truncated" in proc.stderr


PLAIN = '''
import torch
from tensordict.nn import TensorDictModuleBase


class Plain(TensorDictModuleBase):
    """A user heuristic with no condition set: any TensorDict module that acts."""

    def __init__(self):
        super().__init__()
        self.in_keys, self.out_keys = ["observation", "desired_goal"], ["action"]

    def forward(self, td):
        obs, goal = td.get("observation"), td.get("desired_goal")
        move = (10 * (goal - obs[..., :3])).clamp(-1, 1)
        td.set("action", torch.cat([move, torch.zeros_like(move[..., :1])], -1))
        return td
'''


def test_a_user_heuristic_without_conditions_trains_and_evaluates_and_a_vanished_one_still_lets_the_actor_play(tmp_path):
    src = tmp_path / "plain.py"
    src.write_text(PLAIN)
    run = tmp_path / "run"
    train(cfg_with(*TINY, f"heuristic.source={src}:Plain"), run)  # in-run evaluations check no milestones
    assert not list(run.rglob("eval/milestone/*.csv"))
    r = evaluate_run(run, episodes=2, num_envs=2, heuristic=True)
    assert r["milestone_names"] == [] and "milestones_reached" not in r and r["heuristic"]["milestone_names"] == []
    src.unlink()  # the user's file is gone: the actor is still evaluated, its milestones are not
    with pytest.warns(UserWarning, match="milestones are not checked"):
        r = evaluate_run(run, episodes=2, num_envs=2)
    assert r["episodes"] == 2 and r["milestone_names"] == []


def test_eval_heuristic_cli_writes_json_and_refuses_bad_input_in_one_line(tmp_path):
    out = tmp_path / "h.json"
    ok = subprocess.run([sys.executable, str(ROOT / "recipes/eval_heuristic.py"), "env.task=FetchReach-v4", "episodes=3",
                         "num_envs=2", f"out={out}", f"hydra.run.dir={tmp_path / 'h'}"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert "FetchReach-v4 superior: 100.0%" in ok.stdout and "over 4 episodes" in ok.stdout  # 3 rounded up to 2 envs
    assert json.loads(out.read_text())["episodes"] == 4
    # each was a Hydra traceback, exit 1 (episodes=0 played 10 episodes), until session 45
    for override, says in (("env.task=FetchFly-v0", "No heuristic for task 'FetchFly-v0'"),
                           ("heuristic.variant=best", "Unknown heuristic variant 'best' for FetchReach-v4"),
                           ("episodes=0", "episodes=0: must be an integer >= 1."),
                           ("num_envs=0", "num_envs=0: must be an integer >= 1."),
                           ("heuristic.source=/nonexistent/mine.py:Mine", "heuristic.source: no file /nonexistent/mine.py"),
                           ("heuristic.source=no_such_package:Mine", "no module 'no_such_package' can be imported here")):
        task = [] if override.startswith("env.task=") else ["env.task=FetchReach-v4"]
        bad = subprocess.run([sys.executable, str(ROOT / "recipes/eval_heuristic.py"), *task, override,
                              f"out={tmp_path / 'bad.json'}", f"hydra.run.dir={tmp_path / 'h'}"], capture_output=True, text=True)
        lines = [ln for ln in bad.stderr.splitlines() if ln.startswith("eval_heuristic:")]
        assert bad.returncode == 2 and len(lines) == 1 and says in lines[0], (override, bad.stderr[-1500:])
        assert "Traceback" not in bad.stderr and not (tmp_path / "bad.json").exists(), override
