"""Report: tables and figures from summaries (synthetic, exact) and from a tiny real sweep."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from torchrl_sherpa.report import collect, load_summaries, table_i, table_ii, write_report

ROOT = Path(__file__).resolve().parents[1]


def _summary(task, label, seed, curve, variant="superior", heuristic=80.0):
    from torchrl_sherpa.metrics import auc

    frames = [0, 50, 100]
    return {"task": task, "label": label, "method": label.split("+")[0].split("-")[0], "variant": variant,
            "seed": seed, "eval_curve": {"frames": frames, "success": curve},
            "max_success": 100 * max(curve), "auc": auc(frames, curve), "heuristic_success": heuristic}


def _write(root: Path, s: dict) -> None:
    d = root / s["task"] / s["label"] / s["variant"] / f"seed{s['seed']}"
    d.mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps(s))


@pytest.fixture
def synthetic(tmp_path):
    runs = tmp_path / "runs"
    for s in [
        _summary("FetchPush-v4", "sherpa", 0, [0.0, 1.0, 1.0]),    # Max 100, AUC 75
        _summary("FetchPush-v4", "sherpa", 1, [0.0, 0.5, 0.5]),    # Max 50, AUC 37.5
        _summary("FetchPush-v4", "herpa", 0, [0.0, 0.0, 1.0]),     # Max 100, AUC 25
        _summary("PandaStack-v3", "sherpa", 0, [0.0, 0.2, 0.4]),   # AUC 20
        _summary("PandaStack-v3", "herpa", 0, [0.0, 0.4, 0.8]),    # AUC 40
        _summary("FetchPush-v4", "sherpa-seg5", 0, [0.0, 0.2, 0.2]),
        _summary("FetchPush-v4", "sherpa+pr", 0, [0.0, 0.6, 0.6]),
        _summary("FetchPush-v4", "sherpa+pr-seg3", 0, [0.0, 0.3, 0.3]),
        _summary("FetchPush-v4", "sherpa", 0, [0.0, 0.1, 0.1], variant="inferior", heuristic=40.0),
    ]:
        _write(runs, s)
    return runs


def test_table_i_numbers(synthetic):
    header, rows = table_i(collect(load_summaries(synthetic)))
    assert header == ["method", "FetchPush-v4 Max", "FetchPush-v4 AUC", "PandaStack-v3 Max", "PandaStack-v3 AUC",
                      "Norm over FetchPush-v4", "category"]  # sherpa+pr has no PandaStack run
    by = {r[0]: r for r in rows}
    assert set(by) == {"herpa", "sherpa", "sherpa+pr", "heuristic"}  # -seg<n> ablations and inferior runs stay out
    std = np.std([75.0, 37.5], ddof=1)
    assert by["sherpa"][1:5] == ["75.0 ± 35.4", f"56.25 ± {std:.2f}", "40.0", "20.00"]
    # Norm over the common task only: FetchPush best AUC 56.25 (sherpa)
    assert by["sherpa"][5] == "1.000" and by["herpa"][5] == f"{25 / 56.25:.3f}"
    assert by["sherpa+pr"][1:5] == ["60.0", "45.00", "–", "–"] and by["sherpa+pr"][5] == f"{45 / 56.25:.3f}"
    assert by["heuristic"][1] == "80.0 ± 0.0"  # measured by the learning runs (no heuristic runs here)
    assert [r[6] for r in rows] == ["RL+Heu"] * 3 + ["Heuristic"]


def test_table_i_norm_over_every_task_when_complete_and_none_when_no_task_is_common(tmp_path):
    for task, label, curve in [("FetchPush-v4", "sherpa", [0.0, 1.0, 1.0]), ("FetchPush-v4", "herpa", [0.0, 0.0, 1.0]),
                               ("PandaStack-v3", "sherpa", [0.0, 0.2, 0.4]), ("PandaStack-v3", "herpa", [0.0, 0.4, 0.8])]:
        _write(tmp_path / "full", _summary(task, label, 0, curve))
    header, rows = table_i(collect(load_summaries(tmp_path / "full")))
    by = {r[0]: r for r in rows}
    assert header[5] == "Norm"  # the paper's: every method ran every task
    assert by["sherpa"][5] == f"{(1 + 20 / 40) / 2:.3f}" and by["herpa"][5] == f"{(25 / 75 + 1) / 2:.3f}"
    _write(tmp_path / "apart", _summary("FetchPush-v4", "sherpa", 0, [0.0, 1.0, 1.0]))
    _write(tmp_path / "apart", _summary("PandaStack-v3", "herpa", 0, [0.0, 0.4, 0.8]))
    header, rows = table_i(collect(load_summaries(tmp_path / "apart")))
    assert header[5] == "Norm over no common task" and [r[5] for r in rows] == ["–", "–", "–"]


def test_table_i_norm_leaves_out_a_cell_with_no_auc_whichever_method_has_it(tmp_path):
    # a run whose summary has no AUC (NaN: no evaluation) is a task that method did not run: Norm
    # is over the other tasks, and does not depend on which method's cell is the empty one
    for missing in ("sherpa", "herpa"):
        for label, push, stack in (("sherpa", [0.0, 1.0, 1.0], [0.0, 0.2, 0.4]), ("herpa", [0.0, 0.0, 1.0], [0.0, 0.4, 0.8])):
            _write(tmp_path / missing, _summary("FetchPush-v4", label, 0, push) | ({"auc": float("nan")} if label == missing else {}))
            _write(tmp_path / missing, _summary("PandaStack-v3", label, 0, stack))
        header, rows = table_i(collect(load_summaries(tmp_path / missing)))
        assert header[5] == "Norm over PandaStack-v3"
        assert {r[0]: r[5] for r in rows} == {"sherpa": f"{20 / 40:.3f}", "herpa": "1.000", "heuristic": "–"}


def test_a_cell_whose_seeds_ran_different_budgets_is_named_in_the_report(synthetic, tmp_path):
    s = json.loads((synthetic / "FetchPush-v4/sherpa/superior/seed1/summary.json").read_text())
    (synthetic / "FetchPush-v4/sherpa/superior/seed1/summary.json").write_text(json.dumps({**s, "total_frames": 200}))
    result = write_report(synthetic, tmp_path / "out")
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Cells whose seeds ran different budgets" in md
    assert "- FetchPush-v4 / sherpa / superior: seed 0 0, seed 1 200 frames" in md
    assert json.loads((tmp_path / "out" / "results.json").read_text())["mixed_budgets"] == [
        "FetchPush-v4 / sherpa / superior: seed 0 0, seed 1 200 frames"] and result["runs"] == 9


def test_a_report_for_a_variant_no_run_used_names_the_variants_there(synthetic, tmp_path):
    with pytest.raises(ValueError, match=r"variant='superiour'.*inferior, superior"):
        write_report(synthetic, tmp_path / "out", variant="superiour")


def test_table_i_groups_il_rl_and_rl_heu_methods_in_that_order(tmp_path):
    for label in ("sherpa", "sac_her", "gail", "bc", "herpa"):
        _write(tmp_path, _summary("FetchReach-v4", label, 0, [0.0, 0.5, 1.0]))
    _, rows = table_i(collect(load_summaries(tmp_path)))
    assert [(r[0], r[-1]) for r in rows] == [("bc", "IL"), ("gail", "IL"), ("sac_her", "RL"), ("herpa", "RL+Heu"),
                                             ("sherpa", "RL+Heu"), ("heuristic", "Heuristic")]


def test_table_ii_splits_short_and_long_horizon(synthetic):
    header, rows = table_ii(collect(load_summaries(synthetic)))
    assert header == ["task", "herpa Max", "herpa AUC", "sherpa Max", "sherpa AUC", "sherpa+pr Max", "sherpa+pr AUC"]
    assert [r[0] for r in rows] == ["*short-horizon*", "FetchPush-v4", "*long-horizon*", "PandaStack-v3"]


def test_synthetic_report_has_every_figure(synthetic, tmp_path):
    result = write_report(synthetic, tmp_path / "report")
    names = sorted(p.name for p in result["figures"])
    assert names == ["curves_FetchPush-v4.png", "curves_PandaStack-v3.png", "heuristics_FetchPush-v4.png",
                     "segments_FetchPush-v4.png", "segments_FetchPush-v4_sherpa+pr.png"]
    assert set(result["tables"]) == {"table_i", "table_ii", "segments", "heuristic_variants"}
    header, rows = result["tables"]["segments"]
    assert header == ["task", "method", "n=2 Max", "n=2 AUC", "n=3 Max", "n=3 AUC", "n=5 Max", "n=5 AUC"]
    assert rows == [["FetchPush-v4", "sherpa", "75.0 ± 35.4", "56.25 ± 26.52", "–", "–", "20.0", "15.00"],
                    ["FetchPush-v4", "sherpa+pr", "60.0", "45.00", "30.0", "22.50", "–", "–"]]
    with pytest.raises(FileNotFoundError, match="No summary.json"):
        write_report(tmp_path / "empty", tmp_path / "r2")


def test_fig5_for_every_label_that_ran_both_heuristic_variants(synthetic, tmp_path):
    for s in (_summary("FetchPush-v4", "sherpa@fast", 0, [0.0, 0.8, 0.9]),
              _summary("FetchPush-v4", "sherpa@fast", 0, [0.0, 0.4, 0.6], variant="inferior", heuristic=40.0),
              _summary("PandaStack-v3", "herpa", 0, [0.0, 0.2, 0.2], variant="inferior", heuristic=30.0)):
        _write(synthetic, s)
    result = write_report(synthetic, tmp_path / "report")
    fig5 = sorted(p.name for p in result["figures"] if p.name.startswith("heuristics_"))
    assert fig5 == ["heuristics_FetchPush-v4.png", "heuristics_FetchPush-v4_sherpa@fast.png",
                    "heuristics_PandaStack-v3_herpa.png"]
    tables = result["tables"]
    # sherpa's table as before; each heuristic column is the mean over that variant's runs on the task
    assert tables["heuristic_variants"][1] == [["FetchPush-v4", "10.0", "7.50", "75.0 ± 35.4", "56.25 ± 26.52",
                                                "40.0 ± 0.0", "80.0 ± 0.0"]]
    header, rows = tables["heuristic_variants:sherpa@fast"]
    assert header == ["task", "sherpa@fast inferior Max", "sherpa@fast inferior AUC", "sherpa@fast superior Max",
                      "sherpa@fast superior AUC", "heuristic inferior", "heuristic superior"]
    assert rows == [["FetchPush-v4", "60.0", "35.00", "90.0", "62.50", "40.0 ± 0.0", "80.0 ± 0.0"]]
    assert tables["heuristic_variants:herpa"][1] == [["PandaStack-v3", "20.0", "15.00", "80.0", "40.00",
                                                     "30.0", "80.0 ± 0.0"]]
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Heuristic quality (Fig. 5): `sherpa@fast`" in md and "heuristics_FetchPush-v4_sherpa@fast.png" in md


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_report_from_a_tiny_real_sweep_with_wandb(tiny_sweep, tmp_path):
    out = tmp_path / "report"
    env = dict(os.environ, WANDB_MODE="offline", OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "report.py"), str(tiny_sweep), "--out", str(out),
                           "--wandb"], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    md = (out / "report.md").read_text()
    assert "| sherpa |" in md and "| sherpa-seg3 |" not in md.split("## Number of segments")[0]
    assert "| heuristic | 100.0 ± 0.0 | – |" in md  # FetchReach heuristic, two seeds
    for png in ("curves_FetchReach-v4.png", "segments_FetchReach-v4.png", "heuristics_FetchReach-v4.png"):
        w, h = _png_size(out / png)
        assert (w, h) == (600, 400)
    results = json.loads((out / "results.json").read_text())
    cells = {(c["label"], c["variant"]): c["seeds"] for c in results["cells"]}
    assert cells[("sherpa", "superior")] == [0, 1] and cells[("sherpa", "inferior")] == [0]
    (run,) = (out / "wandb").glob("offline-run-*")  # tables and images went to the (offline) W&B run
    # Fig. 3, 4, 5 and where the in-run evals stall (FetchReach's one milestone, logged by every run)
    assert len(list(run.glob("files/media/images/report/*.png"))) == 4
    assert (out / "milestones_FetchReach-v4.png").is_file()
    tables = {p.name.split("_0_")[0] for p in run.glob("files/media/table/report/*.table.json")}
    assert tables == {"table_i", "table_ii", "segments", "heuristic_variants"}


def _final_eval(run_dir: Path, frames: int, actor: float, heuristic: float, p: float, same: bool | None = None) -> None:
    paired = {"mcnemar_p": p} if same is None else {"mcnemar_p": p, "same_episodes": same}
    (run_dir / f"eval_{frames}frames_500ep_seed0.json").write_text(json.dumps(
        {"success": actor, "episodes": 500, "heuristic": {"success": heuristic}, "paired": paired}))


def test_milestone_table_shows_where_the_actor_and_the_heuristic_stall(tmp_path):
    from torchrl_sherpa.screening import milestone_table

    names = ["block1_grasped", "block1_placed", "block2_grasped", "stacked"]
    for seed, (actor, heur) in enumerate([([0.5, 0.2, 0.0, 0.0], [1.0, 0.9, 0.9, 0.8]),
                                          ([0.3, 0.0, 0.0, 0.0], [1.0, 0.9, 0.8, 0.7])]):
        _write(tmp_path, {**_summary("FetchStack-v0", "sherpa", seed, [0.0, 0.0, 0.0]), "total_frames": 100})
        (tmp_path / "FetchStack-v0/sherpa/superior" / f"seed{seed}" / "eval_100frames_500ep_seed0.json").write_text(
            json.dumps({"success": 0.0, "episodes": 500, "milestone_names": names, "milestones_reached": actor,
                        "heuristic": {"success": heur[-1], "milestone_names": names, "milestones_reached": heur}}))
    _write(tmp_path, {**_summary("FetchStack-v0", "sac_her", 0, [0.0, 0.0, 0.0]), "total_frames": 100})  # no eval_run
    header, rows = milestone_table(collect(load_summaries(tmp_path)))
    assert [r[1] for r in rows] == ["sherpa"]
    row = dict(zip(header, rows[0]))
    assert row["seeds"] == "2" and row["success % (actor / heuristic)"] == "0.0 ± 0.0 / 75.0 ± 7.1"
    assert row["milestones reached, % of episodes (actor / heuristic)"] == (
        "block1_grasped 40/100 · block1_placed 10/90 · block2_grasped 0/85 · stacked 0/75")
    # a third seed evaluated with another condition set (an older file) is left out, not averaged
    _write(tmp_path, {**_summary("FetchStack-v0", "sherpa", 2, [0.0, 0.0, 0.0]), "total_frames": 100})
    (tmp_path / "FetchStack-v0/sherpa/superior/seed2/eval_100frames_500ep_seed0.json").write_text(json.dumps(
        {"success": 0.0, "episodes": 500, "milestone_names": names[:3], "milestones_reached": [1.0, 1.0, 1.0]}))
    header, rows = milestone_table(collect(load_summaries(tmp_path)))
    assert rows[0][3] == "2" and rows[0][-1].startswith("block1_grasped 40/100")
    # a seed without the heuristic's side: the actor's shares only, for every seed alike
    (tmp_path / "FetchStack-v0/sherpa/superior/seed2/eval_100frames_500ep_seed0.json").write_text(json.dumps(
        {"success": 0.0, "episodes": 500, "milestone_names": names, "milestones_reached": [0.1, 0.0, 0.0, 0.0]}))
    header, rows = milestone_table(collect(load_summaries(tmp_path)))
    assert rows[0][3] == "3" and rows[0][4] == "0.0 ± 0.0"
    assert rows[0][-1] == "block1_grasped 30 · block1_placed 7 · block2_grasped 0 · stacked 0"


def test_the_milestone_figure_reads_the_in_run_milestone_scalars_in_task_order(tmp_path):
    from torchrl_sherpa.heuristics import make_heuristic
    from torchrl_sherpa.figures import _mean_curves
    from torchrl_sherpa.screening import milestone_curves

    order = list(make_heuristic("FetchStack-v0").condition_names)
    for seed, grasp in enumerate([(0.0, 0.5, 1.0), (0.0, 0.1, 0.6)]):
        s = {**_summary("FetchStack-v0", "sherpa+pr", seed, [0.0, 0.0, 0.2]), "total_frames": 100}
        _write(tmp_path, s)
        folder = tmp_path / "FetchStack-v0/sherpa+pr/superior" / f"seed{seed}" / "logger" / "scalars/eval/milestone"
        folder.mkdir(parents=True)
        for name in reversed(order):  # files in no particular order; a resumed run logged 50 twice
            values = grasp if name == order[0] else (0.0, 0.0, 0.0)
            (folder / f"{name}.csv").write_text(f"0,{values[0]}\n50,0.9\n50,{values[1]}\n100,{values[2]}\n")
    _write(tmp_path, {**_summary("FetchStack-v0", "sac_her", 0, [0.0, 0.0, 0.0]), "total_frames": 100})  # none logged
    runs = {s["seed"]: s for s in load_summaries(tmp_path) if s["label"] == "sherpa+pr"}
    frames, share = milestone_curves(runs[0])[order[0]]
    assert list(milestone_curves(runs[0])) == order
    assert frames.tolist() == [0, 50, 100] and share.tolist() == [0.0, 0.5, 1.0]
    x, mean = _mean_curves(list(runs.values()))[order[0]]
    assert np.allclose(mean, [0.0, 30.0, 80.0])
    assert milestone_curves({**runs[0], "_path": str(tmp_path / "nowhere")}) == {}
    out = write_report(tmp_path, tmp_path / "report")
    assert [f.name for f in out["figures"] if f.name.startswith("milestones")] == ["milestones_FetchStack-v0.png"]
    assert (tmp_path / "report/milestones_FetchStack-v0.png").stat().st_size > 10_000
    assert "![milestones_FetchStack-v0](milestones_FetchStack-v0.png)" in (tmp_path / "report/report.md").read_text()
    # a task whose runs logged no milestones has no such figure
    other = write_report(tmp_path / "FetchStack-v0/sac_her", tmp_path / "report2")
    assert not any(f.name.startswith("milestones") for f in other["figures"])


def test_final_table_pairs_each_actor_with_its_heuristic_and_counts_seeds_significantly_above(tmp_path):
    from torchrl_sherpa.screening import final_table

    for seed, (a, h, p) in enumerate([(0.95, 0.85, 1e-6), (0.90, 0.85, 0.2), (0.80, 0.85, 0.01)]):
        s = {**_summary("FetchReach-v4", "sherpa", seed, [0.0, 0.5, 0.9], variant="inferior"), "total_frames": 100}
        _write(tmp_path, s)
        _final_eval(tmp_path / "FetchReach-v4/sherpa/inferior" / f"seed{seed}", 100, a, h, p)
    _write(tmp_path, _summary("FetchReach-v4", "sac_her", 0, [0.0, 0.5, 0.9], variant="inferior"))  # no eval_run
    header, rows = final_table(collect(load_summaries(tmp_path)))
    assert len(rows) == 1
    row = dict(zip(header, rows[0]))
    assert (row["label"], row["heuristic"], row["seeds"]) == ("sherpa", "inferior", "3/3")
    assert row["final actor %"] == f"88.3 ± {np.std([95.0, 90.0, 80.0], ddof=1):.1f}"
    assert row["seeds above (p < 0.05)"] == "1/3"  # seed 1 is above but not significantly; seed 2 is below
    assert row["McNemar p per seed"] == "1e-06, 0.2, 0.01"
    # the preset table gives each seed's p too, not a count of seeds
    from torchrl_sherpa.screening import lever_table

    for seed, p in enumerate([3e-4, 0.5]):
        s = {**_summary("FetchReach-v4", "sherpa@fast", seed, [0.0, 0.5, 0.9], variant="inferior"), "total_frames": 100}
        _write(tmp_path, s)
        _final_eval(tmp_path / "FetchReach-v4/sherpa@fast/inferior" / f"seed{seed}", 100, 0.9, 0.85, p)
    header, rows = lever_table(collect(load_summaries(tmp_path)), variant="inferior")
    by = {r[1]: dict(zip(header, r)) for r in rows}
    assert by["sherpa"]["McNemar p"] == "1e-06, 0.2, 0.01" and by["sherpa@fast"]["McNemar p"] == "0.0003, 0.5"
    assert by["sherpa@fast"]["CPU min"] == "–"  # summaries written before cpu_time_s existed
    for seed, cpu in enumerate([600.0, 720.0]):  # the training process's CPU seconds, in minutes
        s = {**_summary("FetchReach-v4", "sherpa@fast", seed, [0.0, 0.5, 0.9], variant="inferior"),
             "total_frames": 100, "cpu_time_s": cpu, "wall_time_s": 2 * cpu}
        (tmp_path / "FetchReach-v4/sherpa@fast/inferior" / f"seed{seed}" / "summary.json").write_text(json.dumps(s))
    header, rows = lever_table(collect(load_summaries(tmp_path)), variant="inferior")
    row = {r[1]: dict(zip(header, r)) for r in rows}["sherpa@fast"]
    assert (row["CPU min"], row["wall min"]) == (f"11 ± {np.std([10, 12], ddof=1):.0f}", f"22 ± {np.std([20, 24], ddof=1):.0f}")


def test_panda_pairs_written_before_their_episodes_were_checked_read_unpaired(tmp_path):
    # panda-gym ends episodes on success: an eval_run result without "same_episodes" compared other
    # episodes after the first round, so its McNemar p means nothing and no seed counts as above
    from torchrl_sherpa.screening import final_table, lever_table

    for seed, same in enumerate([None, True]):
        _write(tmp_path, {**_summary("PandaPush-v3", "sherpa@fast", seed, [0.0, 0.5, 0.9], variant="inferior"),
                          "total_frames": 100})
        _final_eval(tmp_path / "PandaPush-v3/sherpa@fast/inferior" / f"seed{seed}", 100, 0.95, 0.85, 1e-4, same)
    _write(tmp_path, {**_summary("PandaPush-v3", "sherpa", 0, [0.0, 0.5, 0.9], variant="inferior"), "total_frames": 100})
    header, rows = final_table(collect(load_summaries(tmp_path)))
    row = {r[1]: dict(zip(header, r)) for r in rows}["sherpa@fast"]
    assert row["McNemar p per seed"] == "unpaired, 0.0001" and row["seeds above (p < 0.05)"] == "1/2"
    header, rows = lever_table(collect(load_summaries(tmp_path)), variant="inferior")
    assert {r[1]: dict(zip(header, r)) for r in rows}["sherpa@fast"]["McNemar p"] == "unpaired, 0.0001"
    # a seed with no final evaluation: the row says how many seeds its final columns average
    _write(tmp_path, {**_summary("PandaPush-v3", "sherpa@fast", 2, [0.0, 0.5, 0.9], variant="inferior"), "total_frames": 100})
    header, rows = lever_table(collect(load_summaries(tmp_path)), variant="inferior")
    assert {r[1]: dict(zip(header, r)) for r in rows}["sherpa@fast"]["seeds"] == "3 (2 evaluated)"


def test_runs_in_progress_read_the_budget_a_resume_asked_for(tmp_path):
    from omegaconf import OmegaConf

    from torchrl_sherpa.screening import runs_in_progress
    from torchrl_sherpa.training.config import make_config

    run = tmp_path / "PandaPush-v3" / "sherpa" / "superior" / "seed1"
    (run / "checkpoints" / "ckpt_000000020990").mkdir(parents=True)
    (run / "checkpoints" / "ckpt_000000020990" / "state.pt").write_bytes(b"")  # complete
    (run / "checkpoints" / "ckpt_000000030000.tmp").mkdir()  # a save cut off mid-write does not count
    (run / "config.yaml").write_text(OmegaConf.to_yaml(make_config(["env.task=PandaPush-v3", "seed=1",
                                                                    "collector.total_frames=20000"])))
    assert runs_in_progress(tmp_path)[0][4] == "20990 of 20000"
    for n in (1, 2):  # a finished 20k screen run taken on to 50k, then resumed again
        (run / f"config.resume-{n}.yaml").write_text("collector:\n  total_frames: 50000\n")
    assert runs_in_progress(tmp_path) == [["PandaPush-v3", "sherpa", "superior", "1", "20990 of 50000", str(run)]]


def _report_tables(out: Path) -> dict:
    results = json.loads((out / "results.json").read_text())
    def under_runs(path):  # the same place under either runs tree
        parts = Path(path).parts
        return "/".join(parts[parts.index("runs") + 1:])

    kept = sorted(under_runs(d["kept"]) for d in results["duplicates"])
    return {"tables": results["tables"], "cells": results["cells"], "runs": results["runs"],
            "in_progress": results["in_progress"], "kept": kept}


def test_archived_records_regenerate_the_report_without_the_run_directories(tiny_sweep, tmp_path):
    import shutil
    import time

    env = dict(os.environ, WANDB_MODE="disabled", OMP_NUM_THREADS="1")

    def report(*args):
        proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "report.py"), *map(str, args)],
                              capture_output=True, text=True, env=env, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return proc.stdout

    src = tmp_path.resolve() / "runs"
    shutil.copytree(tiny_sweep, src)
    run0 = src / "FetchReach-v4" / "sherpa" / "superior" / "seed0"
    _final_eval(run0, 200, 0.9, 0.8, 0.01)  # the final-actor and milestone tables read eval files
    dup = src / "older" / "FetchReach-v4" / "sherpa" / "superior" / "seed1"  # a second summary of one seed
    shutil.copytree(src / "FetchReach-v4" / "sherpa" / "superior" / "seed1", dup)
    old = time.time() - 3600
    os.utime(dup / "summary.json", (old, old))  # older: the report keeps the first
    going = src / "FetchReach-v4" / "sherpa-seg3" / "superior" / "seed1"
    (going / "summary.json").unlink()  # stopped before its end: listed in progress
    report(src, "--out", tmp_path / "direct")
    out = report(src, "--out", tmp_path / "block", "--archive")
    assert "archived 9 run records" in out
    archived = tmp_path / "block" / "runs"
    assert not list(archived.rglob("checkpoints")) and not list(archived.rglob("state.pt"))
    record = json.loads((archived / "FetchReach-v4" / "sherpa" / "superior" / "seed0" / "record.json").read_text())
    assert record["last_checkpoint_frames"] == 200 and record["left_out"] == []
    assert {"config.yaml", "summary.json", "eval_200frames_500ep_seed0.json", ".hydra/overrides.yaml"} <= set(record["files"])
    assert record["copied_from"] == str(run0)
    shutil.rmtree(src)  # the machine is gone, and a checkout gives every file the same new time
    now = time.time()
    for p in archived.rglob("*"):
        os.utime(p, (now, now + (1 if "older" in p.parts else 0)))
    report(archived, "--out", tmp_path / "again")
    direct = _report_tables(tmp_path / "direct")
    assert direct["in_progress"][0][-1] == str(going) and direct["kept"] == ["FetchReach-v4/sherpa/superior/seed1"]
    assert "final" in direct["tables"] and direct["tables"]["final"]["rows"]
    assert _report_tables(tmp_path / "again") == direct
    assert f"# Results from `{archived}`" in (tmp_path / "again" / "report.md").read_text()
    # the records of a results block are committed with it (a bare ``runs/`` is ignored elsewhere)
    ignored = subprocess.run(["git", "check-ignore", "-q", "docs/results/block/runs/T/m/v/seed0/summary.json"], cwd=ROOT)
    assert ignored.returncode == 1
    assert subprocess.run(["git", "check-ignore", "-q", "runs/T/m/v/seed0/summary.json"], cwd=ROOT).returncode == 0


def test_an_archive_keeps_every_scalar_csv_the_logger_files_in_subfolders(tmp_path):
    # the CSV logger files "eval/milestone/stacked" as scalars/eval/milestone/stacked.csv: a
    # pattern of one level kept only the losses, and the in-run eval, train and time metrics were lost
    from torchrl_sherpa.training.rundir import archive_runs

    run = tmp_path / "runs" / "FetchStack-v0" / "sherpa+pr" / "superior" / "seed0"
    scalars = run / "sherpa+pr_FetchStack-v0_superior_s0" / "scalars"
    for name in ("alpha", "eval/success", "eval/milestone/stacked", "time/env_steps_per_s"):
        (scalars / name).parent.mkdir(parents=True, exist_ok=True)
        (scalars / f"{name}.csv").write_text("0,0.0\n2500,0.5\n")
    (run / "config.yaml").write_text("seed: 0\n")
    (record,) = archive_runs(tmp_path / "runs", tmp_path / "archive")
    prefix = "sherpa+pr_FetchStack-v0_superior_s0/scalars/"
    assert sorted(record["files"]) == ["config.yaml"] + [prefix + n for n in (
        "alpha.csv", "eval/milestone/stacked.csv", "eval/success.csv", "time/env_steps_per_s.csv")]
    copy = tmp_path / "archive" / "FetchStack-v0" / "sherpa+pr" / "superior" / "seed0"
    assert (copy / prefix / "eval/milestone/stacked.csv").read_text() == "0,0.0\n2500,0.5\n"


def test_an_archived_run_in_progress_keeps_its_frames_and_a_new_archive_replaces_its_record(tmp_path):
    from omegaconf import OmegaConf

    from torchrl_sherpa.screening import runs_in_progress
    from torchrl_sherpa.training.config import make_config
    from torchrl_sherpa.training.rundir import RunDir, archive_runs

    root, dest = tmp_path / "runs", tmp_path / "archive"
    run = root / "PandaPush-v3" / "sherpa" / "inferior" / "seed2"

    def checkpoint(frames):
        (run / "checkpoints" / f"ckpt_{frames:012d}").mkdir(parents=True)
        (run / "checkpoints" / f"ckpt_{frames:012d}" / "state.pt").write_bytes(b"x")

    checkpoint(50000)
    cfg = make_config(["env.task=PandaPush-v3", "seed=2", "heuristic.variant=inferior", "collector.total_frames=100000"])
    (run / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    (run / "sherpa_sac.log").write_text("x" * 200_000)
    (run / "videos").mkdir()
    (run / "videos" / "eval_0.mp4").write_bytes(b"v")
    (record,) = archive_runs(root, dest, max_bytes=100_000)
    assert record["files"] == ["config.yaml"] and record["left_out"] == ["sherpa_sac.log (200000 bytes > max_bytes=100000)"]
    copy = dest / "PandaPush-v3" / "sherpa" / "inferior" / "seed2"
    assert sorted(p.name for p in copy.iterdir()) == ["config.yaml", "record.json"]
    assert RunDir(copy).last_frames() == 50000 and RunDir(tmp_path).last_frames() is None
    # the row names the run to resume, not the copy
    assert runs_in_progress(dest) == [["PandaPush-v3", "sherpa", "inferior", "2", "50000 of 100000", str(run.resolve())]]
    # the run finishes and is evaluated: archived again, the copy has its summary and evaluation
    (run / "summary.json").write_text("{}")
    (run / "eval_100000frames_500ep_seed0.json").write_text("{}")
    archive_runs(root, dest)
    assert (copy / "summary.json").is_file() and runs_in_progress(dest) == []
    # then it goes on to 150,000 (its summary kept aside) and the evaluation is deleted: the copy follows
    (run / "summary.json").rename(run / "summary_100000frames.json")
    (run / "eval_100000frames_500ep_seed0.json").unlink()
    (run / "config.resume-1.yaml").write_text("collector:\n  total_frames: 150000\n")
    checkpoint(120000)
    archive_runs(root, dest)
    assert sorted(p.name for p in copy.iterdir()) == ["config.resume-1.yaml", "config.yaml", "record.json",
                                                      "sherpa_sac.log", "summary_100000frames.json"]
    assert runs_in_progress(dest)[0][4] == "120000 of 150000"
    os.utime(copy / "summary_100000frames.json", (1.0, 1.0))  # a checkout's time, not the run's
    (again,) = archive_runs(dest, tmp_path / "second")  # an archive of the archive still names the run
    assert again["copied_from"] == str(run.resolve()) and again["last_checkpoint_frames"] == 120000
    assert again["mtimes"] == {"summary_100000frames.json": (run / "summary_100000frames.json").stat().st_mtime}
    # a place that holds another run's record, or other files, is refused; so are trees inside each other
    other = root / "PandaPush-v3" / "sherpa" / "inferior" / "seed3"
    other.mkdir()
    (other / "config.yaml").write_text("seed: 3\n")
    with pytest.raises(ValueError, match="the record of another run"):
        RunDir(other).copy_record(copy)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="files that are not a run record"):
        RunDir(other).copy_record(tmp_path / "busy")
    with pytest.raises(ValueError, match="is the runs tree itself"):
        archive_runs(root, root)
    with pytest.raises(ValueError, match="lies inside dest"):
        archive_runs(root / "PandaPush-v3", root)
    with pytest.raises(FileNotFoundError, match="not a run directory"):
        RunDir(tmp_path / "nothing").copy_record(dest / "x")
    for _ in range(2):  # a dest inside the runs tree: its copies are not copied again
        assert len(archive_runs(root, root / "archive")) == 2
    assert not list((root / "archive").rglob("archive")) and not list(tmp_path.rglob("*.record-tmp"))


def _outcome_eval(run_dir: Path, frames: int, wins: list[int], starts: list[float], seed: int = 0) -> None:
    (run_dir / f"eval_{frames}frames_{len(wins)}ep_seed{seed}.json").write_text(json.dumps(
        {"success": sum(wins) / len(wins), "episodes": len(wins), "seed": seed,
         "outcomes": {"per_episode": {"success": wins, "goal_distance_start": starts}}}))


def test_between_table_pairs_two_labels_actors_episode_by_episode(tmp_path):
    from torchrl_sherpa.metrics import mcnemar_exact
    from torchrl_sherpa.screening import between_table

    starts = [0.1 * (i + 1) for i in range(10)]
    plays = {"sherpa+pr": [1, 1, 1, 1, 1, 1, 1, 1, 0, 0],   # 8 of 10
             "rlingua": [1, 1, 1, 0, 0, 0, 0, 0, 0, 1],     # 4 of 10: 3 in common, 1 its own
             "sac_her": [0] * 10}
    for lab, wins in plays.items():
        _write(tmp_path, {**_summary("FetchStack-v0", lab, 0, [0.0, 0.0, 0.5]), "total_frames": 100})
        _outcome_eval(tmp_path / "FetchStack-v0" / lab / "superior/seed0", 100, wins, starts)
    _write(tmp_path, {**_summary("FetchStack-v0", "herpa", 0, [0.0, 0.0, 0.0]), "total_frames": 100})  # counts only
    _final_eval(tmp_path / "FetchStack-v0/herpa/superior/seed0", 100, 0.0, 1.0, 1e-9)
    header, rows = between_table(collect(load_summaries(tmp_path)))
    by = {(r[3], r[4]): dict(zip(header, r)) for r in rows}
    assert list(by) == [("sherpa+pr", "rlingua"), ("sherpa+pr", "sac_her"), ("rlingua", "sac_her")]
    row = by[("sherpa+pr", "rlingua")]
    assert (row["A %"], row["B %"], row["episodes"]) == ("80.0", "40.0", "10")
    assert row["both / A only / B only / neither"] == "3 / 5 / 1 / 1"
    assert row["McNemar p (A vs B)"] == f"{mcnemar_exact(5, 1):.2g}"
    assert by[("sherpa+pr", "sac_her")]["both / A only / B only / neither"] == "0 / 8 / 0 / 2"
    # an evaluation of other episodes (another eval seed) is not paired, and says so
    (tmp_path / "FetchStack-v0/sac_her/superior/seed0/eval_100frames_10ep_seed0.json").unlink()
    _outcome_eval(tmp_path / "FetchStack-v0/sac_her/superior/seed0", 100, [0] * 10, starts[::-1], seed=1)
    header, rows = between_table(collect(load_summaries(tmp_path)))
    row = {(r[3], r[4]): dict(zip(header, r)) for r in rows}[("sherpa+pr", "sac_her")]
    assert row["McNemar p (A vs B)"] == "not the same episodes" and row["both / A only / B only / neither"] == "–"
    # in the report, with its title
    write_report(tmp_path, tmp_path / "report")
    md = (tmp_path / "report/report.md").read_text()
    assert "## Final actors paired with each other on the same episodes" in md and "| 3 / 5 / 1 / 1 |" in md


def test_speed_table_compares_the_first_success_step_on_the_episodes_both_solved(tmp_path):
    from torchrl_sherpa.screening import speed_table

    def per(success, first):
        return {"per_episode": {"success": success, "steps_to_success": first, "goal_distance_start": [0.1] * 4}}

    for seed, (actor, heur) in enumerate([
        (per([1, 1, 0, 1], [20, 30, 45, 50]), per([1, 1, 1, 0], [40, 30, 40, -1])),  # both solved: 0 and 1
        (per([1, 0, 1, 1], [10, 35, 60, 25]), per([1, 1, 1, 0], [40, 40, 40, 40])),  # both solved: 0, 2
    ]):
        _write(tmp_path, {**_summary("FetchStack-v0", "sherpa+pr", seed, [0.0, 0.5, 0.7]), "total_frames": 100})
        (tmp_path / "FetchStack-v0/sherpa+pr/superior" / f"seed{seed}" / "eval_100frames_4ep_seed0.json").write_text(
            json.dumps({"success": 0.75, "episodes": 4, "outcomes": actor, "heuristic": {"success": 0.75, "outcomes": heur}}))
    _write(tmp_path, {**_summary("FetchStack-v0", "sac_her", 0, [0.0, 0.0, 0.0]), "total_frames": 100})
    _final_eval(tmp_path / "FetchStack-v0/sac_her/superior/seed0", 100, 0.0, 1.0, 1e-9)  # counts only: no row
    header, rows = speed_table(collect(load_summaries(tmp_path)))
    assert [r[1] for r in rows] == ["sherpa+pr"]
    row = dict(zip(header, rows[0]))
    assert (row["seeds"], row["episodes both solved"]) == ("2", "4")
    assert row["first success step, actor / heuristic"] == f"{(20 + 30 + 10 + 60) / 4:.1f} / {(40 + 30 + 80) / 4:.1f}"
    assert row["actor sooner / same / later"] == "2 / 1 / 1"
    # episode 2 (seed 0) and episode 1 (seed 1): the actor's success held at some step, not the last;
    # the heuristic's episode 3 of seed 1 likewise
    assert row["solved, then undone by the end (actor / heuristic)"] == "2 / 1"


def test_the_critics_figure_reads_each_runs_critic_loss_and_logged_range(tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    from torchrl_sherpa.cells import run_scalar
    from torchrl_sherpa.figures import _return_range
    from torchrl_sherpa.training import make_config

    for seed, q_max in enumerate([(1.0, -2.0, -3.0), (5.0, 400.0, 4000.0)]):  # seed 1 diverges
        s = {**_summary("FetchStack-v0", "sherpa", seed, [0.0, 0.0, 0.2]), "total_frames": 100}
        _write(tmp_path, s)
        run = tmp_path / "FetchStack-v0/sherpa/superior" / f"seed{seed}"
        scalars = run / "logger" / "scalars"
        (scalars / "critic").mkdir(parents=True)
        (scalars / "loss_qvalue.csv").write_text(f"0,1.0\n50,0.2\n100,{0.3 if seed == 0 else 400.0}\n")
        (scalars / "critic" / "q_max.csv").write_text("".join(f"{f},{v}\n" for f, v in zip((0, 50, 100), q_max)))
        (scalars / "critic" / "q_min.csv").write_text("0,-1.0\n50,-15.0\n100,-21.0\n")
        OmegaConf.save(make_config(["optim.gamma=0.95", f"seed={seed}"]), run / "config.yaml")
    _write(tmp_path, {**_summary("FetchStack-v0", "sac_her", 0, [0.0, 0.0, 0.0]), "total_frames": 100})  # logged none
    runs = {(s["label"], s["seed"]): s for s in load_summaries(tmp_path)}
    frames, loss = run_scalar(runs[("sherpa", 1)], "loss_qvalue")
    assert frames.tolist() == [0, 50, 100] and loss.tolist() == [1.0, 0.2, 400.0]
    assert run_scalar(runs[("sac_her", 0)], "loss_qvalue") is None
    assert _return_range(runs[("sherpa", 0)]) == (-20.0, 0.0)
    assert _return_range(runs[("sac_her", 0)]) is None  # no config beside it
    figs = _capture_figures(monkeypatch)
    out = write_report(tmp_path, tmp_path / "report")
    assert [f.name for f in out["figures"] if f.name.startswith("critics")] == ["critics_FetchStack-v0.png"]
    assert (tmp_path / "report/critics_FetchStack-v0.png").stat().st_size > 10_000
    assert "![critics_FetchStack-v0](critics_FetchStack-v0.png)" in (tmp_path / "report/report.md").read_text()
    fig = figs["critics_FetchStack-v0.png"]
    losses = [a for a in fig.axes if a.get_visible() and a.get_ylabel() == "critic loss"]
    assert [a.get_title() for a in losses] == ["sherpa"]  # sac_her logged no loss: no panel
    assert np.allclose(losses[0].get_ylim(), (0.2 / 1.5, 400.0 * 1.5))
    assert [ln.get_ydata()[-1] for ln in losses[0].get_lines()] == [0.3, 400.0]
    (values,) = [a for a in fig.axes if a.get_visible() and a.get_ylabel() == "critic value"]
    lines = values.get_lines()
    assert sorted(float(ln.get_ydata()[-1]) for ln in lines[:4]) == [-21.0, -21.0, -3.0, 4000.0]
    assert sorted(float(ln.get_ydata()[0]) for ln in lines[4:]) == [-20.0, 0.0]  # the return range's edges


def _capture_figures(monkeypatch) -> dict:
    """Every figure the report saves, by file name, still open for the test to read."""
    from matplotlib.figure import Figure

    figs, save = {}, Figure.savefig

    def savefig(self, path, *args, **kwargs):
        figs[Path(path).name] = self
        return save(self, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return figs


def test_the_critics_figure_keeps_to_finite_positive_losses_and_marks_non_finite_ones(tmp_path, monkeypatch):
    from torchrl_sherpa.cells import collect
    from torchrl_sherpa.figures import _return_range, plot_critics

    def run(label, seed, loss, q=None, config=None):
        _write(tmp_path, {**_summary("FetchStack-v0", label, seed, [0.0, 0.0, 0.2]), "total_frames": 100})
        d = tmp_path / "FetchStack-v0" / label / "superior" / f"seed{seed}"
        (d / "x/scalars/critic").mkdir(parents=True)
        (d / "x/scalars/loss_qvalue.csv").write_text(loss)
        if q:
            (d / "x/scalars/critic/q_max.csv").write_text(q)
            (d / "x/scalars/critic/q_min.csv").write_text(q)
        if config is not None:
            (d / "config.yaml").write_text(config)

    run("sherpa", 0, "0,1.0\n50,nan\n100,0.3\n", q="0,1\n50,inf\n100,2\n", config="optim: {gamma: 0.95\n")
    run("sherpa", 1, "0,2.0\n50,inf\n100,0.5\n")
    run("iq_learn", 0, "0,-5\n50,-2\n100,-1\n")  # negative by design: not on a log scale
    run("herpa", 0, "100,0.25\n")  # one point
    figs = _capture_figures(monkeypatch)
    cells = collect(load_summaries(tmp_path))
    assert _return_range(cells[("FetchStack-v0", "sherpa", "superior")].runs[0]) is None  # malformed config
    assert plot_critics(cells, "FetchStack-v0", "superior", tmp_path / "c.png") == tmp_path / "c.png"
    fig = figs["c.png"]
    tops = {a.get_title(): a for a in fig.axes if a.get_visible() and a.get_ylabel() == "critic loss"}
    assert sorted(tops) == ["herpa", "sherpa"]
    assert np.allclose(tops["sherpa"].get_ylim(), (0.25 / 1.5, 2.0 * 1.5))  # the finite positive values only
    solid = [ln for ln in tops["sherpa"].get_lines() if ln.get_linestyle() == "-"]
    assert [ln.get_ydata().tolist() for ln in solid] == [[1.0, 0.3], [2.0, 0.5]]
    crosses = [ln for ln in tops["sherpa"].get_lines() if ln.get_marker() == "x"]
    assert [ln.get_xdata().tolist() for ln in crosses] == [[50.0], [50.0]]
    assert [ln.get_marker() for ln in tops["herpa"].get_lines()] == ["."]
    # the logged range is drawn without a config to give its edges (sherpa seed 0's is malformed)
    values = [a for a in fig.axes if a.get_visible() and a.get_ylabel() == "critic value"]
    assert len(values) == 1 and [ln.get_ydata().tolist() for ln in values[0].get_lines()] == [[1.0, 2.0]] * 2
    # only non-positive losses: no figure
    cells = {k: v for k, v in cells.items() if k[1] == "iq_learn"}
    assert plot_critics(cells, "FetchStack-v0", "superior", tmp_path / "none.png") is None


def test_run_scalar_merges_the_scalars_of_a_resume_under_another_exp_name(tmp_path):
    from torchrl_sherpa.cells import read_scalar_csv, run_scalar
    from torchrl_sherpa.screening import milestone_curves

    # the first leg's folder sorts after the resumed one's by name, and file times say nothing
    # (a git checkout of an archive): the legs' own steps order them
    first, second = tmp_path / "z_first/scalars", tmp_path / "a_resumed/scalars"
    for d, text in ((first, "0,1.0\n100,2.0\n"), (second, "100,5.0\n150,3.0\ninf,9\n")):
        (d / "eval/milestone").mkdir(parents=True)
        (d / "loss_qvalue.csv").write_text(text)
        (d / "eval/milestone/grasp.csv").write_text(text)
    steps, values = run_scalar({"_path": str(tmp_path)}, "loss_qvalue")
    assert steps.tolist() == [0, 100, 150] and values.tolist() == [1.0, 5.0, 3.0]  # the resume wins step 100
    grasp = milestone_curves({"_path": str(tmp_path), "task": "FetchStack-v0"})["grasp"]
    assert grasp[0].tolist() == [0, 100, 150] and grasp[1].tolist() == [1.0, 5.0, 3.0]
    assert read_scalar_csv(first / "loss_qvalue.csv", second / "loss_qvalue.csv")[1].tolist() == [1.0, 5.0, 3.0]
    assert read_scalar_csv(second / "loss_qvalue.csv", first / "loss_qvalue.csv")[1].tolist() == [1.0, 2.0, 3.0]


def test_no_critics_figure_without_a_logged_critic_loss(tmp_path):
    from torchrl_sherpa.figures import plot_critics
    from torchrl_sherpa.cells import collect

    _write(tmp_path, {**_summary("FetchReach-v4", "sherpa", 0, [0.0, 0.5, 1.0]), "total_frames": 100})
    cells = collect(load_summaries(tmp_path))
    assert plot_critics(cells, "FetchReach-v4", "superior", tmp_path / "c.png") is None
    assert not (tmp_path / "c.png").exists()
