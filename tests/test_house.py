"""The layout: import graph, module sizes, the method registry end to end, one evaluation path
(same episodes for a built-in and a loaded heuristic), one run directory per heuristic source,
and resume checked against the checkpoint's config."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_sherpa.checkpoint import CheckpointError
from torchrl_sherpa.training import (
    Method,
    RunDir,
    build_run,
    evaluate_heuristic,
    get_method,
    heuristic_id,
    make_config,
    register_method,
    train,
)
from torchrl_sherpa.training.methods import relay_policy, split_replay, unregister_method

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "torchrl_sherpa"
CONFIG_DIR = str(ROOT / "recipes" / "config")
REACH = "torchrl_sherpa.heuristics.strategies:ReachHeuristic"
TINY = [
    "env.task=FetchReach-v4", "collector.total_frames=200", "collector.frames_per_batch=10",
    "collector.learning_starts=100", "replay_buffer.batch_size=32", "replay_buffer.size=10000",
    "network.hidden=[32,32]", "network.obs_norm_episodes=1", "eval.every_frames=100", "eval.episodes=2",
    "eval.num_envs=2", "checkpoint.every_frames=100", "logger.backend=csv", "progress_bar=false",
]


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph() -> dict[str, set[str]]:
    """``module -> modules of the package it imports``, imports inside functions included.

    ``from pkg import name`` points at ``pkg.name`` when that is a module, else at ``pkg``.
    Importing a submodule also runs its parents' ``__init__``; those implicit edges are left out
    (as import linters do), explicit imports of a package are kept.
    """
    modules = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            graph[mod].update(t for t in targets if t in modules and t != mod)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    cycles, state, stack = [], {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return cycles


def test_the_package_import_graph_has_no_circle():
    graph = _import_graph()
    assert "torchrl_sherpa.training.trainer" in graph["torchrl_sherpa.training.recording"]  # the graph sees edges
    assert _cycles(graph) == []


def test_components_do_not_import_the_assembly():
    graph = _import_graph()
    floor = ("torchrl_sherpa.relay", "torchrl_sherpa.mixing", "torchrl_sherpa.injection", "torchrl_sherpa.replay",
             "torchrl_sherpa.her", "torchrl_sherpa.evaluation", "torchrl_sherpa.video", "torchrl_sherpa.checkpoint",
             "torchrl_sherpa.metrics", "torchrl_sherpa.rewards")
    for mod in graph:
        if mod.startswith(floor) or mod.startswith(("torchrl_sherpa.envs", "torchrl_sherpa.heuristics")):
            up = [t for t in graph[mod] if t.startswith("torchrl_sherpa.training")]
            assert not up, (mod, up)


#: public classes that are records of one run or loop, filled by the code that owns them, shown by
#: that code's own examples (the config sections are shown by ``training/config.py``'s)
_NO_EXAMPLE = {"Round", "TrainerReplay", "HeuristicCheck", "BuildContext", "MethodParts", "SherpaRun"}


def test_every_public_class_shows_an_example():
    """Each public class of the package has an ``Examples:`` docstring (doctested above), but for
    exceptions (named ``*Error``, ``RunDirLocked``, ``ResumeRefused``, ``TrainingInterrupted``),
    config sections (``*Config``) and the records named in ``_NO_EXAMPLE``."""
    missing = []
    for path in sorted(PKG.rglob("*.py")):
        for node in ast.parse(path.read_text()).body:
            if not isinstance(node, ast.ClassDef) or node.name.startswith("_") or node.name in _NO_EXAMPLE:
                continue
            if node.name.endswith(("Error", "Config", "Locked", "Refused", "Interrupted")):
                continue
            if ">>>" not in (ast.get_docstring(node) or ""):
                missing.append(f"{path.relative_to(PKG)}:{node.name}")
    assert missing == [], missing


def test_no_module_in_training_is_over_400_lines():
    sizes = {p.name: len(p.read_text().splitlines()) for p in (PKG / "training").glob("*.py")}
    assert max(sizes.values()) <= 400, sizes


@pytest.fixture
def sherpa_soft():
    """A method added by one registry entry: SHERPA's relay and split, Polyak target updates."""
    method = register_method(Method("sherpa_soft", "SHERPA with Polyak targets", collect=relay_policy,
                                     replay=split_replay, target_update="soft", segments=True))
    yield method
    unregister_method("sherpa_soft")


def test_a_method_added_by_one_entry_runs_end_to_end(sherpa_soft, tmp_path):
    from torchrl.objectives import SoftUpdate

    from torchrl_sherpa import RelayPolicy

    # the Hydra command line knows it (the method config group), typed like the others
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        cfg = compose("sherpa_sac", overrides=[*TINY, "method=sherpa_soft", "relay.num_segments=3"])
    assert cfg.method == "sherpa_soft"
    run = build_run(cfg, tmp_path / "built")
    assert isinstance(run.policy, RelayPolicy) and isinstance(run.target_updater, SoftUpdate)
    summary = train(cfg, tmp_path / "run")
    assert summary["label"] == "sherpa_soft-seg3" and summary["updates"] > 0
    assert summary["eval_curve"]["frames"] == [0, 100, 200]
    assert RunDir(tmp_path / "run").read_summary().method == "sherpa_soft"


def test_registry_refuses_duplicates_and_bad_names():
    with pytest.raises(ValueError, match="already registered"):
        register_method(get_method("sherpa"))
    with pytest.raises(ValueError, match="lower-case"):
        register_method(Method("Sherpa-X", "bad", collect=relay_policy, replay=split_replay))
    with pytest.raises(ValueError, match="Methods: sherpa, herpa"):
        get_method("ppo")


def test_a_loaded_heuristic_plays_the_same_episodes_as_the_built_in_one():
    # checking user code must not use up a reset of the evaluation env: the same seeded envs
    # play the same episodes, so a run's actor and its (user) heuristic pair episode by episode
    built = evaluate_heuristic("FetchReach-v4", "superior", 4, seed=0, num_envs=2, outcomes_gamma=0.95)
    loaded = evaluate_heuristic("FetchReach-v4", "superior", 4, seed=0, num_envs=2, source=REACH, outcomes_gamma=0.95)
    a, b = built["outcomes"]["per_episode"], loaded["outcomes"]["per_episode"]
    assert a["goal_distance_start"] == pytest.approx(b["goal_distance_start"])
    assert len(set(a["goal_distance_start"])) == 4  # four different episodes, not one repeated
    assert a["success"] == b["success"] and a["steps"] == b["steps"]
    assert loaded["variant"] == heuristic_id("superior", REACH) != built["variant"] == "superior"


def test_the_run_directory_depends_on_the_heuristic_source(tmp_path):
    def run_dir(*overrides):
        with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
            cfg = compose("sherpa_sac", overrides=[*TINY, *overrides], return_hydra_config=True)
        return OmegaConf.to_container(cfg.hydra.run, resolve=True)["dir"]

    built, user = run_dir(), run_dir(f"heuristic.source={REACH}")
    other = run_dir(f"heuristic.source={tmp_path}/mine.py:ReachHeuristic")
    assert built == "runs/FetchReach-v4/sherpa/superior/seed0"
    assert user.startswith("runs/FetchReach-v4/sherpa/user-ReachHeuristic-") and len({built, user, other}) == 3
    # a user-heuristic run writes its own summary; the built-in run's is not returned for it
    summary = train(make_config([*TINY, "method=heuristic", f"heuristic.source={REACH}"]), tmp_path / "user")
    assert summary["variant"] == heuristic_id("superior", REACH) and summary["heuristic_source"] == REACH


def test_resume_refuses_a_changed_config_and_records_a_safe_change(tmp_path):
    cfg = make_config(TINY)
    train(cfg, tmp_path)
    (tmp_path / "summary.json").unlink()  # as if stopped after its last checkpoint
    original = (tmp_path / "config.yaml").read_text()
    with pytest.raises(CheckpointError, match=r"optim\.gamma: 0\.95 -> 0\.9.*relay\.num_segments: 2 -> 3"):
        train(make_config([*TINY, "resume=auto", "optim.gamma=0.9", "relay.num_segments=3"]), tmp_path)
    assert (tmp_path / "config.yaml").read_text() == original and not list(tmp_path.glob("config.resume-*"))
    summary = train(make_config([*TINY, "resume=auto", "collector.total_frames=300"]), tmp_path)
    assert summary["total_frames"] == 300 and summary["eval_curve"]["frames"] == [0, 100, 200, 300]
    assert (tmp_path / "config.yaml").read_text() == original  # never overwritten
    amended = OmegaConf.load(tmp_path / "config.resume-1.yaml")
    assert amended.collector.total_frames == 300 and amended.resume == "auto"
    assert json.loads((tmp_path / "summary.json").read_text())["resumed_from"].endswith("ckpt_000000000200")


def test_old_import_paths_still_work_or_name_their_replacement():
    from torchrl_sherpa import video
    from torchrl_sherpa.evaluation import evaluate
    from torchrl_sherpa.training.evaluation import evaluate as old_evaluate, fit_obs_norm  # noqa: F401
    from torchrl_sherpa.training.heuristic_eval import evaluate_heuristic as old_eh, wilson_interval  # noqa: F401

    assert old_evaluate is evaluate and old_eh is evaluate_heuristic
    for name, new in (("record_run", "torchrl_sherpa.training.record_run"), ("VideoHook", "torchrl_sherpa.training.VideoHook")):
        with pytest.raises(ImportError, match=new.replace(".", r"\.")):
            getattr(video, name)


@pytest.mark.parametrize("module,name,new", [
    ("torchrl_sherpa.training.trainer", "METHODS", "method_names"),
    ("torchrl_sherpa.training.trainer", "make_task_heuristic", "task_heuristic"),
    ("torchrl_sherpa.training.methods", "uses_td3", "agent_kind"),
    ("torchrl_sherpa.training.methods", "LEARNING_METHODS", "m.learns"),
])
def test_removed_names_say_what_replaces_them(module, name, new):
    import importlib

    with pytest.raises(ImportError, match=new):
        getattr(importlib.import_module(module), name)


def test_training_metrics_are_logged(tmp_path):
    summary = train(make_config([*TINY, "logger.log_interval=50"]), tmp_path)
    scalars = tmp_path / "sherpa_FetchReach-v4_superior_s0" / "scalars"  # exp_name: label, task, heuristic, seed
    got = {str(p.relative_to(scalars).with_suffix("")): [line.split(",") for line in p.read_text().split("\n") if line]
           for p in scalars.rglob("*.csv")}  # the CSV logger files "a/b" as scalars/a/b.csv
    for name in ("train/heuristic_share", "train/episode_return", "train/success", "train/buffer_d_h",
                 "train/buffer_d_rl", "train/updates", "time/env_steps_per_s", "time/updates_per_s",
                 "eval/heuristic_success", "eval/success", "critic/q_mean", "critic/q_max", "critic/share_outside",
                 "critic/q_mean_heuristic", "critic/q_mean_actor"):
        assert name in got, (name, sorted(got))
    flat = {k.replace("/", "_"): v for k, v in got.items()}
    share = [float(v) for _, v in flat["train_heuristic_share"]]
    assert all(0.0 < s < 1.0 for s in share)  # the relay hands steps to both
    updates = [float(v) for _, v in flat["train_updates"]]
    assert updates[0] == 0.0 and updates[-1] <= summary["updates"]  # warm-up batches ran no update
    assert {float(v) for _, v in flat["eval_heuristic_success"]} == {summary["heuristic_success"] / 100}
    assert summary["critic_outside_frame"] is None  # a fresh critic near 0, far from 10 past [-20, 0]
    returns = [float(v) for _, v in flat["train_episode_return"]]
    assert all(-50.0 <= r <= 0.0 for r in returns)  # FetchReach: -1 per step not at the goal, 50 steps


def test_a_resumed_runs_first_update_rate_counts_only_its_own_updates():
    from types import SimpleNamespace

    from torchrl_sherpa.training.observers import TrainMetrics

    ops = {}
    trainer = SimpleNamespace(register_op=lambda name, op: ops.setdefault(name, []).append(op))
    stepper = SimpleNamespace(updates=0)  # as build_run makes it, before the restore
    metrics = TrainMetrics(None, stepper, None, 100)
    metrics.register(trainer)
    stepper.updates = 5000  # restore_run: the updates before the resume
    for op in ops["setup"]:  # Trainer.train() starts
        op()
    assert metrics.updates0 == 5000


def test_wandb_runs_are_grouped_tagged_and_named_per_label_heuristic_and_seed(tmp_path):
    names = set()
    for overrides in ([], ["relay.num_segments=5"], ["heuristic.variant=inferior"], ["seed=1"]):
        run = build_run(make_config([*TINY, "logger.backend=wandb", "logger.tags=[mine]", *overrides]),
                        tmp_path / str(len(names)))
        exp = run.logger.experiment
        try:
            names.add(exp.name)
            label = "sherpa-seg5" if overrides == ["relay.num_segments=5"] else "sherpa"
            assert exp.group == f"FetchReach-v4/{label}" and exp.job_type == "train"
            assert set(exp.tags) >= {"mine", "FetchReach-v4", label}
        finally:
            exp.finish()
    assert len(names) == 4


def _package_modules() -> list[str]:
    import pkgutil

    import torchrl_sherpa

    return sorted(m.name for m in pkgutil.walk_packages(torchrl_sherpa.__path__, "torchrl_sherpa."))


@pytest.mark.parametrize("module", _package_modules())
def test_docstring_examples_of_every_module(module):
    """Every ``>>>`` example in the package runs and prints what it shows (no module is left out)."""
    import doctest
    import importlib

    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS)
    assert result.failed == 0, result
    shown = [ln for ln in Path(mod.__file__).read_text().splitlines() if ">>>" in ln and "+SKIP" not in ln]
    if shown:
        assert result.attempted > 0, f"{module} shows examples that doctest does not find"
