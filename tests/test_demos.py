"""Demonstrations (torchrl_sherpa.demos), the IL methods end to end on FetchReach, and their
learning test (``-m long``: not in CI)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_sherpa.demos import DemoError, DemoReplay, collect_demos, demo_buffer, load_demos, load_manifest, save_demos
from torchrl_sherpa.envs import make_env
from torchrl_sherpa.heuristics import make_heuristic
from torchrl_sherpa.relay import ACTOR, HEURISTIC
from torchrl_sherpa.training import evaluate_run, get_method, make_config, train
from torchrl_sherpa.training.imitation import IL_METHODS

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.xdist_group("demos")


@pytest.fixture(scope="module")
def reach_demos(tmp_path_factory):
    """Six successful FetchReach episodes, two random ones, on disk."""
    env = make_env("FetchReach-v4", num_envs=3, seed=5)
    demos = collect_demos(env, make_heuristic("FetchReach-v4"), "FetchReach-v4", episodes=6, seed=5, random_episodes=2)
    return save_demos(demos, tmp_path_factory.mktemp("demos") / "reach"), demos


def test_collected_episodes_all_succeed_and_carry_their_id_and_source(reach_demos):
    path, demos = reach_demos
    data = demos.data
    ids = data["episode"].reshape(-1)
    assert ids.unique().numel() == 6 and data.shape[0] == 6 * 50
    for i in ids.unique():
        ep = data[ids == i]
        assert bool(ep["next", "is_success"][-1]) and ep["step"].reshape(-1).tolist() == list(range(50))
    assert bool((data["relay_source"] == HEURISTIC).all())
    assert bool((demos.suboptimal["relay_source"] == ACTOR).all()) and demos.suboptimal.shape[0] == 2 * 50
    m = load_manifest(path)
    assert (m["task"], m["episodes"], m["rows"], m["suboptimal_rows"], m["success_rate"]) == ("FetchReach-v4", 6, 300, 100, 1.0)
    assert m["layout"]["observation_goal"] == [13] and m["layout"]["action"] == [4] and "torchrl" in m["versions"]


def test_saved_demos_load_back_exactly(reach_demos):
    path, demos = reach_demos
    rb = load_demos(path, task="FetchReach-v4")
    back = rb[:]
    assert len(rb) == 300
    for key in ("observation", "action", ("next", "observation"), ("next", "reward"), "episode"):
        assert torch.equal(back[key], demos.data[key])
    assert len(load_demos(path, part="suboptimal")) == 100


def test_load_refuses_another_task_another_layout_and_no_demos(reach_demos, tmp_path):
    path, _ = reach_demos
    with pytest.raises(DemoError, match="demonstrations of FetchReach-v4, not of FetchPush-v4"):
        load_demos(path, task="FetchPush-v4")
    with pytest.raises(DemoError, match=r"observation_goal: file \[13\], env \[28\]"):
        load_demos(path, layout={"observation_goal": [28]})
    with pytest.raises(DemoError, match="no manifest.json"):
        load_demos(tmp_path)
    with pytest.raises(DemoError, match="already holds demonstrations"):
        save_demos(reach_demos[1], path)


class _AwayFromGoal(torch.nn.Module):
    def forward(self, obs):
        return torch.ones(*obs.shape[:-1], 4)  # drives the gripper into a corner: never at the goal


def test_a_heuristic_that_never_succeeds_stops_after_a_bounded_number_of_tries():
    env = make_env("FetchReach-v4", num_envs=2, seed=0)
    never = TensorDictModule(_AwayFromGoal(), in_keys=["observation"], out_keys=["action"])
    with pytest.raises(DemoError, match=r"succeeded in 0 of 4 episodes \(max_tries=4\)"):
        collect_demos(env, never, "FetchReach-v4", episodes=2, max_tries=4)
    with pytest.raises(DemoError, match="max_tries=1 is below episodes=2"):
        collect_demos(env, never, "FetchReach-v4", episodes=2, max_tries=1)


def test_minari_round_trip_keeps_every_step(reach_demos, tmp_path, monkeypatch):
    from torchrl_sherpa.demos import export_minari, import_minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    path, demos = reach_demos
    ds = export_minari(path, "fetchreach/heuristic-v0")
    assert ds.total_episodes == 6 and ds.total_steps == 300
    back = load_demos(import_minari("fetchreach/heuristic-v0", "FetchReach-v4", tmp_path / "back"), task="FetchReach-v4",
                      layout=load_manifest(path)["layout"])[:]
    for key in ("observation", "observation_goal", "action", ("next", "desired_goal"), ("next", "reward"), "step"):
        assert torch.equal(back[key], demos.data[key]), key
    assert bool((back["relay_source"] == HEURISTIC).all())
    assert load_manifest(tmp_path / "back")["heuristic"] == "minari:fetchreach/heuristic-v0"


class _SecondEnvFails(torch.nn.Module):
    """The reach heuristic (with its phase entry) in env 0; env 1 is driven away from its goal."""

    def __init__(self):
        super().__init__()
        self.h = make_heuristic("FetchReach-v4")

    def forward(self, td):
        td = self.h(td)
        action = td["action"].clone()
        action[1] = 1.0
        return td.set("action", action)


def test_failed_heuristic_and_random_episodes_make_one_suboptimal_set():
    env = make_env("FetchReach-v4", num_envs=2, seed=0)
    demos = collect_demos(env, _SecondEnvFails(), "FetchReach-v4", episodes=2, random_episodes=1)
    assert demos.manifest["episodes_played"] == 4 and demos.manifest["success_rate"] == 0.5
    # a round's successes beyond the number asked for are played, not kept, and still count
    three = collect_demos(make_env("FetchReach-v4", num_envs=2, seed=0), make_heuristic("FetchReach-v4"),
                          "FetchReach-v4", episodes=3)
    assert (three.episodes, three.manifest["episodes_played"], three.manifest["success_rate"]) == (3, 4, 1.0)
    assert demos.suboptimal.shape[0] == 3 * 50  # two failed heuristic episodes and a random one
    assert "heuristic_phase" in demos.data.keys() and "heuristic_phase" not in demos.suboptimal.keys()


def _rows(n: int, source: int) -> TensorDict:
    return TensorDict({"x": torch.full((n, 1), float(source)), "relay_source": torch.full((n, 1), source)}, [n])


def test_demo_replay_samples_half_demo_half_online_and_waits_for_online_data():
    rb = DemoReplay(demo_buffer(_rows(20, HEURISTIC)), "online", batch_size=8, capacity=100, learning_starts=5)
    with pytest.raises(StopIteration):
        rb._trainer_sample(None)
    rb.extend(TensorDict({"x": torch.zeros(6, 1)}, [6]))  # the actor's rows carry no source: ACTOR
    assert rb.sample()["relay_source"].flatten().tolist() == [1] * 4 + [0] * 4
    assert rb.sizes() == {"demos": 20, "online": 6} and set(rb.buffers()) == {"online"}


def test_demo_replay_offline_modes_store_nothing_collected():
    bc = DemoReplay(demo_buffer(_rows(10, HEURISTIC)), None, batch_size=6)
    bc.extend(TensorDict({"x": torch.zeros(4, 1)}, [4]))
    assert bc.sample()["relay_source"].flatten().tolist() == [1] * 6 and bc.buffers() == {}
    union = DemoReplay(demo_buffer(_rows(10, HEURISTIC)), "union", batch_size=6, suboptimal=demo_buffer(_rows(5, ACTOR)))
    assert union.sizes() == {"demos": 10, "union": 15}
    s = union.sample()["relay_source"].flatten().tolist()
    assert s == [1, 1, 1, 0, 0, 0]  # the union's copies of the demos are union rows (source ACTOR)


def test_the_il_methods_are_registry_entries_with_their_config_file():
    for name in IL_METHODS:
        m = get_method(name)
        assert m.category == "IL" and not m.phase_rewards and (ROOT / "recipes/config/method" / f"{name}.yaml").is_file()


@pytest.mark.parametrize("field,value,match", [
    ("demos.episodes", "0", "demos.episodes=0"),
    ("demos.path", "/nonexistent/demos", "demos.path='/nonexistent/demos' is no directory"),
    ("optim.target_update", "hard", "method=bc has no target network"),
    ("il.actor_lr", "-1", "il.actor_lr=-1"),
])
def test_bad_il_config_is_refused_naming_the_field(tmp_path, field, value, match):
    cfg = make_config(["method=bc", "env.task=FetchReach-v4", f"{field}={value}", "logger.backend=none"])
    with pytest.raises(ValueError, match=match):
        train(cfg, tmp_path)


def test_gail_refuses_a_penalty_centre_its_torchrl_loss_does_not_have(tmp_path):
    cfg = make_config(["method=gail", "env.task=FetchReach-v4", "il.gp_target=0", "logger.backend=none"])
    with pytest.raises(ValueError, match="il.gp_target=0.0: .*method=gail allows only 1"):
        train(cfg, tmp_path)
    cfg = make_config(["method=gail", "env.task=FetchReach-v4", "il.airl_logp_clip=10", "logger.backend=none"])
    with pytest.raises(ValueError, match="il.airl_logp_clip=10.0: .*method=gail has none"):
        train(cfg, tmp_path)
    cfg = make_config(["method=airl", "env.task=FetchReach-v4", "il.airl_logp_clip=0", "logger.backend=none"])
    with pytest.raises(ValueError, match="il.airl_logp_clip=0.0: use a value > 0"):
        train(cfg, tmp_path)


TINY = ["env.task=FetchReach-v4", "collector.total_frames=300", "collector.learning_starts=100",
        "eval.every_frames=300", "eval.episodes=2", "eval.num_envs=2", "replay_buffer.batch_size=32",
        "network.hidden=[16]", "il.hidden=[16]", "network.obs_norm_episodes=1", "logger.backend=csv",
        "progress_bar=false", "eval.heuristic_baseline=false", "checkpoint.every_frames=300"]


@pytest.mark.parametrize("method", list(IL_METHODS))
def test_each_il_method_trains_checkpoints_and_evaluates_end_to_end(method, reach_demos, tmp_path):
    path, _ = reach_demos
    cfg = make_config([*TINY, f"method={method}", f"demos.path={path}", "demos.episodes=6"])
    summary = train(cfg, tmp_path / "run")
    assert summary["total_frames"] == 300 and summary["updates"] > 0
    assert summary["method"] == method and summary["buffer_sizes"]["demos"] == 300
    assert 0.0 <= summary["max_success"] <= 100.0
    result = evaluate_run(tmp_path / "run", episodes=2, num_envs=2)  # rebuilt from config + checkpoint
    assert result["episodes"] == 2


def test_valuedice_runs_nu_ahead_of_its_actor_unless_told_otherwise(reach_demos, tmp_path):
    from torchrl_sherpa.training import build_run

    path, _ = reach_demos
    rates = {}
    for name, extra in (("default", []), ("set", ["il.lr=5e-4", "il.actor_lr=2e-4"])):
        cfg = make_config([*TINY, "method=valuedice", f"demos.path={path}", "demos.episodes=6", *extra])
        run = build_run(cfg, tmp_path / name)
        nu = {id(p) for p in run.loss.nu.parameters()}
        rates[name] = sorted((g["lr"], any(id(p) in nu for p in g["params"])) for g in run.optimizer.param_groups)
        run.collector.shutdown()
    assert rates["default"] == [(1e-4, False), (1e-3, True)]  # the actor, then ν
    assert rates["set"] == [(2e-4, False), (5e-4, True)]


def test_an_il_run_without_demos_path_collects_them_into_its_directory_and_resumes(tmp_path):
    run = tmp_path / "run"
    cfg = make_config([*TINY, "method=gail", "demos.episodes=3", "demos.random_episodes=0",
                       "collector.total_frames=200", "checkpoint.every_frames=100"])
    train(cfg, run)
    m = json.loads((run / "demos" / "manifest.json").read_text())
    assert (m["episodes"], m["seed"]) == (3, 20_000)  # seeded apart from training (0) and eval (10,000)
    # as if cut off after its first checkpoint: the resume reads the demonstrations back
    (run / "summary.json").unlink()
    ckpts = sorted((run / "checkpoints").glob("ckpt_*"))
    assert [c.name for c in ckpts][-1].endswith("200")
    shutil.rmtree(ckpts[-1])
    summary = train(make_config([*TINY, "method=gail", "demos.episodes=3", "demos.random_episodes=0",
                                 "collector.total_frames=200", "checkpoint.every_frames=100", f"resume={run}"]), run)
    assert summary["total_frames"] == 200 and summary["resumed_from"].endswith("100")
    assert json.loads((run / "demos" / "manifest.json").read_text())["created"] == m["created"]  # read, not recollected


def test_demodice_without_suboptimal_data_is_refused(tmp_path):
    env = make_env("FetchReach-v4", num_envs=2, seed=1)
    path = save_demos(collect_demos(env, make_heuristic("FetchReach-v4"), "FetchReach-v4", episodes=2), tmp_path / "d")
    cfg = make_config([*TINY, "method=demodice", f"demos.path={path}", "demos.episodes=2"])
    with pytest.raises(DemoError, match="demodice needs suboptimal data"):
        train(cfg, tmp_path / "run")


def test_collect_demos_recipe_writes_a_demo_directory_and_refuses_a_bad_task(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "recipes/collect_demos.py"), "env.task=FetchReach-v4", "episodes=2",
                          "random_episodes=0", "num_envs=2", f"out={tmp_path / 'd'}", f"hydra.run.dir={tmp_path / 'h'}"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "2 successful episodes (100 steps) of 2 played (100.0%)" in out.stdout
    assert load_manifest(tmp_path / "d")["episodes"] == 2
    bad = subprocess.run([sys.executable, str(ROOT / "recipes/collect_demos.py"), "env.task=FetchReach-v4", "episodes=2",
                          f"hydra.run.dir={tmp_path / 'h'}"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "out=<dir>" in bad.stderr
    # bad input: one line naming it, exit 2, nothing played or written (was a traceback, exit 1, for the
    # task, the variant and the source; a used out= was refused only after every episode was played)
    for override, says in (("env.task=FetchFly-v0", "No heuristic for task 'FetchFly-v0'. Tasks with heuristics:"),
                           ("heuristic.variant=best", "Unknown heuristic variant 'best' for FetchReach-v4"),
                           ("heuristic.source=/nonexistent/mine.py:Mine", "heuristic.source: no file /nonexistent/mine.py"),
                           ("heuristic.source=no_such_package:Mine", "no module 'no_such_package' can be imported here"),
                           ("num_envs=0", "num_envs=0: use 1 or more."),
                           (f"out={tmp_path / 'd'}", "already holds demonstrations")):
        target = [] if override.startswith("out=") else [f"out={tmp_path / 'new'}"]
        bad = subprocess.run([sys.executable, str(ROOT / "recipes/collect_demos.py"), "env.task=FetchReach-v4", "episodes=2",
                              "random_episodes=0", *target, override, f"hydra.run.dir={tmp_path / 'h'}"],
                             capture_output=True, text=True)
        lines = [ln for ln in bad.stderr.splitlines() if ln.startswith("collect_demos:")]
        assert bad.returncode == 2 and len(lines) == 1 and says in lines[0], (override, bad.stderr[-1500:])
        assert "Traceback" not in bad.stderr and not (tmp_path / "new").exists(), override


class _MustNotPlay:
    """A heuristic that fails the test if it is ever asked to act."""

    def __call__(self, td):
        raise AssertionError("the heuristic played although the demo directory was taken")


def test_a_taken_demo_directory_is_refused_before_any_episode_is_played(tmp_path):
    from torchrl_sherpa.training.imitation import collect_task_demos

    save_demos(collect_demos(make_env("FetchReach-v4", num_envs=2, seed=0), make_heuristic("FetchReach-v4"),
                             "FetchReach-v4", episodes=2, random_episodes=0), tmp_path / "d")
    with pytest.raises(DemoError, match="already holds demonstrations"):  # was raised by save_demos, after playing
        collect_task_demos("FetchReach-v4", tmp_path / "d", episodes=2, num_envs=2, random_episodes=0,
                           heuristic=_MustNotPlay())
    with pytest.raises(DemoError, match="num_envs=0: use 1 or more."):
        collect_task_demos("FetchReach-v4", tmp_path / "e", episodes=2, num_envs=0, heuristic=_MustNotPlay())


#: env steps within which each IL method is to reach >= 90% on FetchReach-v4 (500 demonstrations,
#: seed 0): every one of them did within 5,000 in the runs of docs/results/il/ (evaluated every
#: 2,500 steps there); GAIL, AIRL and ValueDICE only at their last evaluation, so they get twice that
IL_BUDGET = {"bc": 5000, "gail": 10000, "airl": 10000, "iq_learn": 5000, "valuedice": 10000, "demodice": 5000}


@pytest.mark.long
@pytest.mark.parametrize("method", list(IL_METHODS))
def test_each_il_method_reaches_90_percent_on_fetch_reach(method, tmp_path):
    cfg = make_config(["env.task=FetchReach-v4", f"method={method}", f"collector.total_frames={IL_BUDGET[method]}",
                       "eval.every_frames=500", "eval.stop_at_success=0.9", "logger.backend=none", "progress_bar=false",
                       "seed=0"])
    summary = train(cfg, tmp_path)
    assert summary["max_success"] >= 90.0, summary
