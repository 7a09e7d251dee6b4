"""Training throughput: torchrl_sherpa's SHERPA loop vs Stable-Baselines3 SAC+HER, side by side.

Same settings for both: one env, UTD 1 (one gradient step per env step), batch 512, MLP 256x3,
``learning_starts`` warm-up excluded from the timing. Prints env-steps/s for each, the ratio,
where our loop's time goes (timed inside the loop: replay routing, sampling, loss + backward +
Adam, target update, and the rest: collector and Trainer bookkeeping), and the cost of the
components alone (env step, heuristic, actor forward, sampling, update with fused and default Adam),
and one update by kind of op (matmul, element-wise, plumbing, optimizer, Python between ops).

    python benchmarks/throughput.py --task FetchPush-v4 --steps 1500
    python benchmarks/throughput.py --compile --device cuda   # the run's compile.update=true, on a GPU
    python benchmarks/throughput.py --asynchronous            # adds collector.asynchronous=true
    python benchmarks/throughput.py --unfused                 # our loops with TorchRL's SACLoss (compile.fused=false)
    python benchmarks/throughput.py --device cuda --compile --cudagraphs --batch-size 4096 --num-envs 8 --quick
    bash benchmarks/gpu_rows.sh                               # the GPU rows of docs/benchmarks.md, one script

``--compile`` runs our loop with ``compile.update=true`` and adds the isolated update eager vs
compiled, interleaved on one batch (``compiled_update``); ``--device`` puts our networks and SB3's
on that device (the envs stay on the CPU). ``--asynchronous`` adds our loop with
``collector.asynchronous=true`` (envs, relay and heuristic in a worker process, overlapping the
updates), same settings otherwise; its in-loop "collector_and_rest" is then the learner's wait.
``--cudagraphs`` adds ``compile.cudagraphs=true`` (forward, backward and Adam as one CUDA graph;
eager off CUDA). ``--batch-size`` sets both loops' batch (ours: ``replay_buffer.batch_size``);
``--num-envs N`` steps N envs per collector step in both (ours: ``env.num_envs``, SB3: a
``DummyVecEnv`` of N), keeping UTD 1 (SB3: ``gradient_steps=N`` per vector step); updates/s is
reported beside env-steps/s. ``--quick`` times the two loops only (no component, matmul or
profiler breakdown), as the GPU script does. Our loss is ``FusedSACLoss`` (``compile.fused=auto``, the default); ``--unfused`` builds TorchRL's
``SACLoss`` in every loop of ours instead. The two updates side by side on one batch are
``benchmarks/update_overhead.py``'s table.

Needs the ``bench`` extra (``pip install -e .[bench]``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch
from hydra import compose, initialize_config_dir

from pathlib import Path
import tempfile

ROOT = Path(__file__).resolve().parents[1]


def _timed(cls, name: str, acc: dict, key: str, on: dict, calls: dict | None = None):
    """Patches ``cls.name`` to add its wall time to ``acc[key]`` (and one to ``calls[key]``) while ``on["on"]``."""
    fn = getattr(cls, name)

    def wrapper(*args, **kwargs):
        if not on["on"]:
            return fn(*args, **kwargs)
        if calls is not None:
            calls[key] = calls.get(key, 0) + 1
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[key] = acc.get(key, 0.0) + time.perf_counter() - t

    setattr(cls, name, wrapper)
    return fn


def ours(task: str, steps: int, learning_starts: int, frames_per_batch: int, seed: int = 0, overrides=()) -> dict:
    """Our loop's env-steps/s after ``learning_starts``, and where its time went *inside* the loop
    (replay routing, balanced sampling, loss + backward + Adam, target update; the rest is the
    collector — env, relay, actor, heuristic — and the Trainer's own bookkeeping)."""
    from torchrl.objectives.utils import TargetNetUpdater

    from torchrl_sherpa.replay import SourceSplitReplayBuffer
    from torchrl_sherpa.training import build_run
    from torchrl_sherpa.training import GuardedOptimizationStepper

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose(
            "sherpa_sac",
            overrides=[
                f"env.task={task}", f"seed={seed}", f"collector.total_frames={learning_starts + steps}",
                f"collector.learning_starts={learning_starts}", f"collector.frames_per_batch={frames_per_batch}",
                "eval.every_frames=100000000", "eval.episodes=1", "eval.num_envs=1",
                "checkpoint.every_frames=100000000", "logger.backend=none", "progress_bar=false", *overrides,
            ],
        )
    acc: dict = {}
    calls: dict = {}  # the timed window's optimisation steps (updates/s)
    on = {"on": False}
    patched = [
        (SourceSplitReplayBuffer, "extend", _timed(SourceSplitReplayBuffer, "extend", acc, "replay_extend", on)),
        (SourceSplitReplayBuffer, "_trainer_sample", _timed(SourceSplitReplayBuffer, "_trainer_sample", acc, "sample_512", on)),
        (GuardedOptimizationStepper, "step", _timed(GuardedOptimizationStepper, "step", acc, "loss_backward_adam", on, calls)),
        # HardUpdate.step and SoftUpdate's (inherited) step both run TargetNetUpdater.step
        (TargetNetUpdater, "step", _timed(TargetNetUpdater, "step", acc, "target_update", on)),
    ]
    try:
        run = build_run(cfg, tempfile.mkdtemp())
        marks = {}

        def mark():
            f = run.trainer.collected_frames
            if "t0" not in marks and f >= learning_starts:
                marks["t0"], marks["f0"] = time.perf_counter(), f
                on["on"] = True
            marks["t1"], marks["f1"] = time.perf_counter(), f

        run.trainer.register_op("post_steps", mark)
        run.trainer.train()
    finally:
        for cls, name, fn in reversed(patched):
            setattr(cls, name, fn)
    frames = marks["f1"] - marks["f0"]
    wall = marks["t1"] - marks["t0"]
    in_loop = {k: 1e3 * v / frames for k, v in acc.items()}
    in_loop["collector_and_rest"] = 1e3 * wall / frames - sum(in_loop.values())
    return {"steps_per_s": frames / wall, "updates_per_s": calls.get("loss_backward_adam", 0) / wall,
            "in_loop_ms_per_step": in_loop, "run": run}


def sac_update(run, batch, optimizer=None) -> None:
    """One SAC update as the run's stepper makes it: loss, backward, optimizer step, zero_grad."""
    optimizer = optimizer if optimizer is not None else run.optimizer
    losses = run.loss(batch)
    sum(v for k, v in losses.items() if k.startswith("loss")).backward()
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)


def median_ms(fn, n: int, blocks: int = 5) -> float:
    """Median over ``blocks`` blocks of the ms per call of ``fn`` over ``n`` calls."""
    times = []
    for _ in range(blocks):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        times.append(1e3 * (time.perf_counter() - t) / n)
    return sorted(times)[len(times) // 2]


def compiled_update(run, n: int = 20, rounds: int = 3) -> dict:
    """One update (loss, backward, the run's Adam) eager and with the loss forward compiled as
    ``compile.update=true`` does it, interleaved on one replay batch: median ms of each, and the
    first compiled call's seconds (the compilation)."""
    from torchrl_sherpa.training.compiling import compiled_loss

    batch = run.replay.sample()
    loss_c = compiled_loss(run.loss)

    def compiled():
        losses = loss_c(batch)
        sum(v for k, v in losses.items() if k.startswith("loss")).backward()
        run.optimizer.step()
        run.optimizer.zero_grad(set_to_none=True)

    t = time.perf_counter()
    compiled()
    compile_s = time.perf_counter() - t
    eager, comp = [], []
    for _ in range(rounds):
        eager.append(median_ms(lambda: sac_update(run, batch), n, blocks=3))
        comp.append(median_ms(compiled, n, blocks=3))
    return {"eager_ms": sorted(eager)[rounds // 2], "compiled_ms": sorted(comp)[rounds // 2], "compile_s": compile_s}


def profile(run, task: str, n: int = 200) -> dict:
    """Each component alone, in ms per call (one env state; a batch of 512 for sampling and update)."""
    from torchrl_sherpa.envs import make_env

    env = make_env(task, seed=1)
    td = env.reset()
    t = time.perf_counter()
    for _ in range(n):
        td = env.rand_step(td)
        td = env.step_mdp(td) if hasattr(env, "step_mdp") else td["next"]
        if td["done"].any():
            td = env.reset()
    env_ms = 1e3 * (time.perf_counter() - t) / n
    batch = run.replay.sample()
    h = run.heuristic
    one = td.select(*h.in_keys)  # one env's state, as the collector hands it to the policy
    t = time.perf_counter()
    for _ in range(n):
        h(one.copy())
    heur_ms = 1e3 * (time.perf_counter() - t) / n
    actor = run.actor
    t = time.perf_counter()
    with torch.no_grad():
        for _ in range(n):
            actor(td.select(*actor.in_keys).copy())
    actor_ms = 1e3 * (time.perf_counter() - t) / n
    t = time.perf_counter()
    for _ in range(50):
        run.replay.sample()
    sample_ms = 1e3 * (time.perf_counter() - t) / 50
    from torchrl_sherpa.training import make_optimizer

    def updates(optimizer, n=10):
        t = time.perf_counter()
        for _ in range(n):
            sac_update(run, batch, optimizer)
            run.target_updater.step()
        return 1e3 * (time.perf_counter() - t) / n

    # the run's (fused) Adam and PyTorch's default Adam, interleaved on the same loss
    plain = make_optimizer(run.loss, lr=1e-3, fused=False)
    fused_ms, plain_ms = [], []
    for _ in range(4):
        fused_ms.append(updates(run.optimizer))
        plain_ms.append(updates(plain))
    update_ms = sorted(fused_ms)[len(fused_ms) // 2]
    plain_ms = sorted(plain_ms)[len(plain_ms) // 2]
    return {"env_step": env_ms, "heuristic": heur_ms, "actor_forward": actor_ms, "sample_512": sample_ms, "sac_update_512": update_ms,
            "sac_update_512_default_adam": plain_ms}


_MATMUL = {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"}
# ops that move, view or allocate memory without arithmetic
_PLUMBING = {
    "aten::view", "aten::_unsafe_view", "aten::reshape", "aten::transpose", "aten::t", "aten::expand",
    "aten::as_strided", "aten::permute", "aten::unsqueeze", "aten::squeeze", "aten::select", "aten::slice",
    "aten::alias", "aten::detach", "aten::empty", "aten::empty_strided", "aten::empty_like", "aten::zeros",
    "aten::to", "aten::_to_copy", "aten::copy_", "aten::clone", "aten::contiguous", "aten::cat",
    "aten::stack", "aten::unbind", "aten::split", "aten::chunk", "aten::narrow", "aten::lift_fresh",
    "aten::resolve_conj", "aten::resolve_neg", "aten::fill_", "aten::zero_", "aten::ones_like",
    "aten::zeros_like", "aten::result_type", "aten::broadcast_tensors",
}


def update_by_op(run, n: int = 20) -> dict:
    """Where one update's time goes by kind of op: torch.profiler's *self* CPU time of every op
    over ``n`` updates (loss + backward + the run's Adam), in ms per update. ``matmul``:
    mm/addmm/bmm/baddbmm; ``optimizer``: the Adam step; ``plumbing``: views, copies and
    allocations; ``elementwise_and_rest``: every other aten op (bias adds, activations and their
    backward, reductions, the loss arithmetic); ``outside_ops``: the update's unprofiled time
    (``unprofiled_ms``, median of 5 blocks of ``n``) minus all ops' self time, i.e. Python and
    dispatch between ops (the profiler's own overhead inflates the ops' times, so this is a lower
    bound and can come out negative). ``update_4_ms``: the same update on a batch of 4 (the
    cost that does not scale with the batch)."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    batch = run.replay.sample()

    def timed(b) -> float:
        for _ in range(3):  # warm-up
            sac_update(run, b)
        return median_ms(lambda: sac_update(run, b), n)

    unprofiled = timed(batch)
    small = timed(batch[:4])
    with torch_profile(activities=[ProfilerActivity.CPU]) as p:
        for _ in range(n):
            sac_update(run, batch)
    kinds = {"matmul": 0.0, "elementwise_and_rest": 0.0, "plumbing": 0.0, "optimizer": 0.0}
    for e in p.key_averages():
        ms = e.self_cpu_time_total / 1e3 / n
        if e.key in _MATMUL:
            kinds["matmul"] += ms
        elif "adam" in e.key.lower() or e.key.startswith("Optimizer."):
            kinds["optimizer"] += ms
        elif e.key in _PLUMBING:
            kinds["plumbing"] += ms
        elif e.key.startswith("aten::"):
            kinds["elementwise_and_rest"] += ms
        # autograd-engine entries and the other record_function ranges: bookkeeping, left to outside_ops
    kinds["outside_ops"] = unprofiled - sum(kinds.values())
    return {"unprofiled_ms": unprofiled, "update_4_ms": small, **kinds}


def record_matmuls(fn) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """Every matrix multiply (aten mm/addmm/bmm/baddbmm) that one call of ``fn`` runs, as
    (op, left operand, right operand), recorded by a dispatch mode."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class _RecordMatmuls(TorchDispatchMode):
        def __init__(self):
            super().__init__()
            self.ops = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            name = func.overloadpacket.__name__
            if name in ("mm", "bmm", "addmm", "baddbmm"):
                a, b = (args[1], args[2]) if name in ("addmm", "baddbmm") else (args[0], args[1])
                self.ops.append((name, a.detach(), b.detach()))
            return func(*args, **(kwargs or {}))

    recorder = _RecordMatmuls()
    with recorder:
        fn()
    return recorder.ops


def update_matmuls(run) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """The :func:`record_matmuls` of one SAC update (loss + backward + Adam) on a sampled batch."""
    batch = run.replay.sample()
    return record_matmuls(lambda: sac_update(run, batch))


def update_matmul_gflop(ops) -> float:
    """Matrix-multiply GFLOP (2 per multiply-add) of recorded ops (:func:`record_matmuls`)."""
    return sum(2 * a.numel() * b.shape[-1] for _, a, b in ops) / 1e9


def matmul_floor_ms(ops, repeats: int = 30) -> float:
    """The update's matrix multiplies alone, replayed back to back on copies of their operands
    (same shapes and memory layouts; addmm's bias add left out), in ms: what this update costs
    at fp32 on this machine with these matmul kernels and nothing else (median of ``repeats``)."""
    # the recorded operands are the update's own (dense strides kept: a transposed weight stays
    # transposed); nothing writes to them here
    calls = [(torch.bmm if name in ("bmm", "baddbmm") else torch.mm, a, b) for name, a, b in ops]
    for f, a, b in calls:  # warm-up
        f(a, b)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for f, a, b in calls:
            f(a, b)
        times.append(time.perf_counter() - t)
    return 1e3 * sorted(times)[len(times) // 2]


def sb3(task: str, steps: int, learning_starts: int, seed: int = 0, device: str = "cpu",
        batch_size: int = 512, num_envs: int = 1) -> dict:
    import gymnasium as gym
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from torchrl_sherpa.envs.make import _register_suites, task_spec

    _register_suites(task_spec(task).suite)
    env = gym.make(task) if num_envs == 1 else DummyVecEnv([lambda: gym.make(task)] * num_envs)
    marks = {}

    class Mark(BaseCallback):
        def _on_step(self) -> bool:
            if "t0" not in marks and self.num_timesteps >= learning_starts:
                marks["t0"], marks["f0"] = time.perf_counter(), self.num_timesteps
            marks["t1"], marks["f1"] = time.perf_counter(), self.num_timesteps
            return True

    model = SAC(
        "MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        batch_size=batch_size, learning_starts=learning_starts, train_freq=1, gradient_steps=num_envs,
        policy_kwargs=dict(net_arch=[256, 256, 256]), seed=seed, device=device, verbose=0,
    )
    model.learn(learning_starts + steps, callback=Mark())
    rate = (marks["f1"] - marks["f0"]) / (marks["t1"] - marks["t0"])
    return {"steps_per_s": rate, "updates_per_s": rate}  # gradient_steps = num_envs: one update per env step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="FetchPush-v4")
    p.add_argument("--steps", type=int, default=1500, help="timed env steps after learning_starts")
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--frames-per-batch", type=int, default=10)
    p.add_argument("--json", default=None, help="also write the figures here")
    p.add_argument("--device", default="cpu", help="cpu | cuda | cuda:<n> (our networks and SB3's)")
    p.add_argument("--compile", action="store_true", help="our loop with compile.update=true, plus eager vs compiled")
    p.add_argument("--asynchronous", action="store_true", help="also our loop with collector.asynchronous=true")
    p.add_argument("--unfused", action="store_true", help="our loops with compile.fused=false (TorchRL's SACLoss)")
    p.add_argument("--cudagraphs", action="store_true", help="our loops with compile.cudagraphs=true (eager off CUDA)")
    p.add_argument("--batch-size", type=int, default=512, help="both loops' batch size")
    p.add_argument("--num-envs", type=int, default=1, help="envs per collector step in both loops (UTD stays 1)")
    p.add_argument("--quick", action="store_true", help="time the loops only: no component, matmul or op breakdown")
    a = p.parse_args()
    if a.num_envs < 1 or a.frames_per_batch % a.num_envs:
        p.error(f"--frames-per-batch={a.frames_per_batch} must be a positive multiple of --num-envs={a.num_envs}.")
    if a.steps < 2 * a.frames_per_batch:  # the timed window runs from one collected batch to a later one
        p.error(f"--steps={a.steps} must be at least 2 x --frames-per-batch={a.frames_per_batch}.")
    from torchrl_sherpa.envs.make import task_spec

    need = a.num_envs * (task_spec(a.task).max_episode_steps + 1)
    if a.learning_starts < need:  # SB3's HER buffer samples only once an episode has ended
        p.error(f"--learning-starts={a.learning_starts} must let every env finish an episode first "
                f"(SB3's HER buffer): at least {need} for {a.num_envs} env(s) of {a.task}.")
    overrides = [f"device={a.device}", f"replay_buffer.batch_size={a.batch_size}", f"env.num_envs={a.num_envs}",
                 *(["compile.update=true"] if a.compile else []), *(["compile.fused=false"] if a.unfused else []),
                 *(["compile.cudagraphs=true", "optim.on_nonfinite=raise"] if a.cudagraphs else [])]
    r_ours = ours(a.task, a.steps, a.learning_starts, a.frames_per_batch, overrides=overrides)
    run = r_ours.pop("run")
    compiled = compiled_update(run) if a.compile and not a.quick else None
    r_async = None
    if a.asynchronous:
        r_async = ours(a.task, a.steps, a.learning_starts, a.frames_per_batch,
                       overrides=[*overrides, "collector.asynchronous=true"])
        r_async.pop("run")
    r_sb3 = sb3(a.task, a.steps, a.learning_starts, device=a.device, batch_size=a.batch_size, num_envs=a.num_envs)
    ratio = r_ours["steps_per_s"] / r_sb3["steps_per_s"]
    out = {
        "task": a.task, "steps": a.steps, "device": a.device, "compile": a.compile, "cudagraphs": a.cudagraphs,
        "fused": not a.unfused, "batch_size": a.batch_size, "num_envs": a.num_envs, "compiled_update": compiled,
        "machine": f"{platform.processor() or platform.machine()}, "
        f"{torch.get_num_threads()} torch threads"
        + (f", {torch.cuda.get_device_name(torch.device(a.device))}" if a.device.startswith("cuda") else ""),
        "torch": torch.__version__,
        "ours_steps_per_s": r_ours["steps_per_s"], "sb3_steps_per_s": r_sb3["steps_per_s"], "ratio": ratio,
        "ours_updates_per_s": r_ours["updates_per_s"], "sb3_updates_per_s": r_sb3["updates_per_s"],
        "in_loop_ms_per_step": r_ours["in_loop_ms_per_step"],
    }
    prof = None
    if not a.quick:
        prof = profile(run, a.task)
        ops = update_matmuls(run)  # one recorded update serves both figures
        gflop = update_matmul_gflop(ops)
        floor_ms = matmul_floor_ms(ops)
        by_op = update_by_op(run)
        out.update(isolated_ms=prof, update_matmul_gflop=gflop, update_matmul_floor_ms=floor_ms, update_by_op_ms=by_op,
                   # the loop's best case: the update's matmuls at this machine's speed plus one env step,
                   # nothing else (no actor, heuristic, sampling, Adam, element-wise ops or Python)
                   ceiling_steps_per_s=1e3 / (floor_ms + prof["env_step"]))
        out["ceiling_ratio_vs_sb3"] = out["ceiling_steps_per_s"] / r_sb3["steps_per_s"]
    if r_async is not None:
        out.update(ours_async_steps_per_s=r_async["steps_per_s"], async_in_loop_ms_per_step=r_async["in_loop_ms_per_step"],
                   async_ratio=r_async["steps_per_s"] / r_sb3["steps_per_s"])
    loop_ms = 1e3 / r_ours["steps_per_s"]
    print(f"torchrl_sherpa SHERPA: {r_ours['steps_per_s']:.1f} env-steps/s ({loop_ms:.1f} ms/step)"
          + (" [compile.fused=false]" if a.unfused else ""))
    print(f"SB3 SAC+HER:           {r_sb3['steps_per_s']:.1f} env-steps/s")
    print(f"ratio ours/SB3:        {ratio:.2f}x   (updates/s: ours {r_ours['updates_per_s']:.1f}, "
          f"SB3 {r_sb3['updates_per_s']:.1f}; batch {a.batch_size}, {a.num_envs} env(s), {a.device}"
          + (", compiled" if a.compile else "") + (", CUDA graphs" if a.cudagraphs else "") + ")")
    if r_async is not None:
        print(f"ours, asynchronous:    {r_async['steps_per_s']:.1f} env-steps/s ({out['async_ratio']:.2f}x SB3, "
              f"{r_async['steps_per_s'] / r_ours['steps_per_s']:.2f}x our synchronous loop)")
    print("inside our loop (ms per env step at UTD 1):")
    for k, v in r_ours["in_loop_ms_per_step"].items():
        print(f"  {k:20s} {v:7.2f}  ({100 * v / loop_ms:4.1f}%)")
    if a.quick:
        if a.json:
            Path(a.json).write_text(json.dumps(out, indent=2))
        return
    print("components alone (ms per call):")
    for k, v in prof.items():
        print(f"  {k:28s} {v:7.2f}")
    print(f"matmul work of one update: {gflop:.2f} GFLOP "
          f"({1e3 * gflop / prof['sac_update_512']:.0f} GFLOP/s at the isolated update's time)")
    print(f"the same matmuls alone:    {floor_ms:.1f} ms ({1e3 * gflop / floor_ms:.0f} GFLOP/s); with one env step "
          f"and nothing else the loop would do {out['ceiling_steps_per_s']:.1f} env-steps/s, "
          f"{out['ceiling_ratio_vs_sb3']:.2f}x SB3")
    print(f"one update by kind of op (profiler self time, ms; unprofiled {by_op['unprofiled_ms']:.1f} ms, "
          f"on a batch of 4 {by_op['update_4_ms']:.1f} ms):")
    for k in ("matmul", "elementwise_and_rest", "plumbing", "optimizer", "outside_ops"):
        print(f"  {k:22s} {by_op[k]:7.2f}  ({100 * by_op[k] / by_op['unprofiled_ms']:4.1f}%)")
    if compiled is not None:
        print(f"one update, batch 512: eager {compiled['eager_ms']:.1f} ms, compiled {compiled['compiled_ms']:.1f} ms "
              f"({compiled['eager_ms'] / compiled['compiled_ms']:.2f}x; first compiled call {compiled['compile_s']:.0f} s)")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
