"""The update's speed options (``compile.*``): each runs on CPU and computes what eager computes."""

import pytest
import torch
import torch._inductor.config as inductor_config

from torchrl_sherpa.training import build_run, make_config, validate_config
from torchrl_sherpa.training.hooks import NonFiniteLossError

BASE = ["env.task=FetchReach-v4", "network.hidden=[32,32]", "logger.backend=none", "progress_bar=false",
        "collector.total_frames=1000", "network.obs_norm_episodes=1"]


def _run(tmp_path, name, *extra):
    return build_run(make_config([*BASE, *extra]), tmp_path / name)


def _batch(run, n=64):
    td = run.env.rollout(n, break_when_any_done=False).reshape(-1)
    td.set("relay_source", (torch.arange(td.shape[0]) % 2).unsqueeze(-1))
    return td


def _steps(run, batch, n=2):
    torch.manual_seed(123)  # the loss's action samples
    out = [run.stepper.step(run.trainer, batch.clone()) for _ in range(n)]
    return out, [p.detach().clone() for p in run.loss.parameters()]


def _same(a, b, atol=1e-5):
    (la, pa), (lb, pb) = a, b
    for x, y in zip(la, lb):
        keys = [k for k in x.keys() if k.startswith("loss")]
        assert keys and keys == [k for k in y.keys() if k.startswith("loss")]
        for k in keys:
            torch.testing.assert_close(x[k], y[k], atol=atol, rtol=1e-4, msg=f"{k} differs")
    assert len(pa) == len(pb)
    for x, y in zip(pa, pb):
        torch.testing.assert_close(x, y, atol=atol, rtol=1e-4)


def test_the_compiled_update_gives_the_eager_losses_and_parameters_on_a_fixed_batch(tmp_path):
    eager = _run(tmp_path, "eager")
    compiled = _run(tmp_path, "compiled", "compile.update=true")
    assert compiled.stepper.compile_update and not eager.stepper.compile_update
    for x, y in zip(eager.loss.parameters(), compiled.loss.parameters()):
        assert torch.equal(x, y)  # the same seed, the same networks
    batch = _batch(eager)
    # Inductor draws its own random numbers unless told to use eager's generator
    with inductor_config.patch(fallback_random=True):
        got = _steps(compiled, batch)
    _same(_steps(eager, batch), got)
    assert compiled.stepper.updates == 2 and compiled.stepper.loss_function(compiled.trainer) is not compiled.trainer.compute_loss


@pytest.mark.parametrize("extra", [
    [],
    ["network.critic_layer_norm=true"],
    ["value.mc_bound=heuristic"],
    ["value.n_step=3"],
    ["+preset=imitate"],
    ["compile.update=true"],
])
def test_the_fused_sac_loss_gives_sac_losses_and_parameters_on_a_fixed_batch(tmp_path, extra):
    from torchrl.objectives import SACLoss

    from torchrl_sherpa.objectives import FusedSACLoss

    eager = _run(tmp_path, "eager", "compile.fused=false", *[e for e in extra if not e.startswith("compile")])
    fused = _run(tmp_path, "fused", "compile.fused=true", *extra)
    inner = getattr(fused.loss, "loss", fused.loss)  # +preset=imitate wraps it
    assert isinstance(inner, FusedSACLoss) and type(getattr(eager.loss, "loss", eager.loss)) is SACLoss
    assert fused.loss.state_dict().keys() == eager.loss.state_dict().keys()  # a resume may switch it
    batch = _batch(eager)
    batch["next", "mc_return"] = torch.where(batch["relay_source"].bool(), -torch.rand(batch.shape[0], 1), float("-inf"))
    batch["steps_to_next_obs"] = torch.randint(1, 4, (batch.shape[0], 1))
    with inductor_config.patch(fallback_random=True):
        _same(_steps(eager, batch), _steps(fused, batch))
    if not extra:
        fused.trainer.train()  # end to end, through the trainer's stepper
        assert fused.stepper.updates > 0


@pytest.mark.parametrize("overrides, why", [
    (["method=td3_her"], "td3_her trains TD3"),
    (["network.num_critics=3"], "uses REDQLoss (network.num_critics=3)"),
    (["method=gail"], "gail builds its own loss"),
])
def test_the_fused_loss_is_refused_where_it_has_no_form(overrides, why):
    with pytest.raises(ValueError, match=r"compile.fused=true computes SAC's twin-critic loss") as err:
        validate_config(make_config(["env.task=FetchReach-v4", "compile.fused=true", *overrides]))
    assert why in str(err.value)


@pytest.mark.parametrize("overrides, expected", [
    ([], "FusedSACLoss"), (["compile.fused=false"], "SACLoss"), (["network.num_critics=3"], "REDQLoss"),
    (["method=td3_her"], "TD3Loss"), (["method=rlingua"], "TD3Loss"), (["method=rlingua", "rlingua.base=sac"], "FusedSACLoss"),
])
def test_compile_fused_auto_fuses_the_sac_loss_wherever_it_has_a_form(tmp_path, overrides, expected):
    run = _run(tmp_path, "auto", *overrides)
    assert type(run.extras["parts"].base_loss).__name__ == expected
    with pytest.raises(ValueError, match="compile.fused='maybe': use auto, true or false"):
        validate_config(make_config(["env.task=FetchReach-v4", "compile.fused=maybe"]))


def test_stacked_forward_names_a_layer_it_has_no_form_for():
    from tensordict import TensorDict

    from torchrl_sherpa.objectives import stacked_forward

    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Dropout(), torch.nn.Linear(4, 1))
    with pytest.raises(TypeError, match="no stacked form for Dropout"):
        stacked_forward(net, TensorDict.from_module(net).expand(2).clone(), torch.zeros(5, 3))


def test_cudagraphs_and_a_cadenced_nan_check_run_on_cpu_and_match_eager(tmp_path):
    eager = _run(tmp_path, "eager")
    batch = _batch(eager)
    expected = _steps(eager, batch, n=3)
    graphed = _run(tmp_path, "graphed", "compile.cudagraphs=true", "compile.check_every=2", "compile.warmup=1")
    _same(expected, _steps(graphed, batch, n=3))
    assert graphed.stepper.updates == 3


def test_a_cadenced_check_raises_at_its_cadence_naming_the_updates(tmp_path):
    run = _run(tmp_path, "nan", "compile.check_every=3")
    batch = _batch(run)
    run.stepper.step(run.trainer, batch.clone())
    bad = batch.clone()
    bad["next", "reward"][0] = float("nan")
    run.stepper.step(run.trainer, bad)  # no host sync here: found at the third update
    with pytest.raises(NonFiniteLossError, match="one of the 3 updates up to update 3"):
        run.stepper.step(run.trainer, batch.clone())


@pytest.mark.parametrize("overrides, field", [
    (["compile.mode=fast"], "compile.mode='fast'"),
    (["compile.check_every=0"], "compile.check_every=0 is out of range"),
    (["compile.cudagraphs=true", "optim.on_nonfinite=skip"], "compile.cudagraphs=true"),
    (["compile.check_every=4", "optim.on_nonfinite=skip"], "compile.check_every=4"),
])
def test_bad_compile_settings_are_refused_naming_the_field(overrides, field):
    with pytest.raises(ValueError) as err:
        validate_config(make_config(["env.task=FetchReach-v4", *overrides]))
    assert field in str(err.value)


@pytest.mark.parametrize("option", ["compile.cudagraphs=true", "compile.update=true"])
def test_compiled_updates_refuse_a_delayed_actor(tmp_path, option):
    # measured: compiled, TD3's critic-only updates gave the actor zero gradients (eager: none),
    # and Adam's momentum moved it; a graph captures one choice of terms
    with pytest.raises(ValueError, match=f"{option.split('=')[0]}=true: the update alternates its terms"):
        _run(tmp_path, "td3", "method=td3_her", option)


def test_a_resume_may_switch_the_speed_options_but_not_the_method():
    from torchrl_sherpa.training.rundir import ResumeRefused, config_changes, refuse_unsafe

    old = make_config(["env.task=FetchReach-v4"])
    new = make_config(["env.task=FetchReach-v4", "compile.update=true", "compile.check_every=8", "compile.fused=true"])
    refuse_unsafe(config_changes(old, new), "resume")  # no error
    with pytest.raises(ResumeRefused, match="optim.lr"):
        refuse_unsafe(config_changes(old, make_config(["env.task=FetchReach-v4", "optim.lr=1e-4"])), "resume")


# -- the GPU path's replay option, on CPU ----------------------------------------------------------

def test_the_replay_stores_where_replay_buffer_device_says(tmp_path):
    from types import SimpleNamespace

    from torchrl_sherpa.replay import make_source_buffers
    from torchrl_sherpa.training.methods import storage_device

    def ctx(value, device):
        return SimpleNamespace(cfg=make_config([f"replay_buffer.device={value}"]), device=torch.device(device))

    # auto follows the run's training device (meta stands in for a GPU here), an explicit one is kept
    assert storage_device(ctx("auto", "meta")) == torch.device("meta")
    assert storage_device(ctx("cpu", "meta")) == torch.device("cpu")
    assert all(b.storage.device == torch.device("meta") for b in make_source_buffers(10, device="meta"))
    run = _run(tmp_path, "split", "replay_buffer.device=auto")
    batch = _batch(run)
    run.replay.extend(batch)
    assert [str(b.storage.device) for b in run.replay.buffers().values()] == ["cpu", "cpu"]
    assert run.replay.sample().device == torch.device("cpu")
    her = _run(tmp_path, "her", "method=sac_her", "replay_buffer.device=auto")
    assert her.replay.buffer.storage.device == torch.device("cpu")


@pytest.mark.parametrize("overrides, message", [
    (["replay_buffer.device=cuda:99" if torch.cuda.is_available() else "replay_buffer.device=cuda"],
     "replay_buffer.device='cuda"),
    (["replay_buffer.device=tpu"], "replay_buffer.device='tpu' is no device"),
    (["method=bc", "replay_buffer.device=auto"], "bc's demonstration replay (DemoReplay) stores on the CPU"),
])
def test_a_replay_device_that_cannot_be_used_is_refused_naming_the_field(overrides, message):
    with pytest.raises(ValueError) as err:
        validate_config(make_config(["env.task=FetchReach-v4", *overrides]))
    assert message in str(err.value)
