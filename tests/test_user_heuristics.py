"""User-written heuristics: loading, validation errors, the shipped LLM example."""

from pathlib import Path

import pytest

from torchrl_sherpa.envs import make_env
from torchrl_sherpa.heuristics import HeuristicValidationError, load_heuristic, validate_heuristic
from torchrl_sherpa.training import evaluate_heuristic

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = f"{ROOT}/examples/llm_reach_heuristic.py:LLMReachHeuristic"

BAD = '''
import torch
from torchrl_sherpa.heuristics import Heuristic, exclusive

class Base(Heuristic):
    condition_names = ("c",)
    def conditions(self, observation, goal):
        return exclusive([observation[..., 0] > 1e9])

class Raises(Base):
    def act(self, o, g, c):
        raise RuntimeError("bad rule")

class WrongShape(Base):
    def act(self, o, g, c):
        return torch.zeros(*o.shape[:-1], 2)

class NotBatched(Base):
    def act(self, o, g, c):
        return torch.zeros(4)

class NonFinite(Base):
    def act(self, o, g, c):
        return torch.full((*o.shape[:-1], 4), float("nan"))

class OutOfBounds(Base):
    def forward(self, td):
        td.set("action", torch.full((*td.batch_size, 4), 3.0))
        return td

class NoAction(Base):
    def forward(self, td):
        return td

class Mixing(Base):
    def act(self, o, g, c):
        return torch.tanh(o[..., :4] - o[..., :4].mean(0, keepdim=True))

class NotExclusive(Base):
    condition_names = ("a", "b")
    def conditions(self, observation, goal):
        t = torch.ones(*observation.shape[:-1], dtype=torch.bool)
        return torch.stack([t, t], -1)
    def act(self, o, g, c):
        return torch.zeros(*o.shape[:-1], 4)

class NotAModule:
    pass
'''


@pytest.fixture(scope="module")
def bad_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("h") / "bad_heuristics.py"
    p.write_text(BAD)
    return p


@pytest.fixture(scope="module")
def env():
    e = make_env("FetchReach-v4", seed=0)
    yield e
    e.close()


@pytest.mark.parametrize(
    "name,match",
    [
        ("Raises", "raised RuntimeError"),
        ("WrongShape", "shape"),
        ("NotBatched", "shape"),
        ("NonFinite", "non-finite"),
        ("OutOfBounds", "bounds"),
        ("NoAction", "no 'action'"),
        ("Mixing", "other states"),
        ("NotExclusive", "mutually exclusive"),
    ],
)
def test_each_validation_failure_has_its_message(bad_file, env, name, match):
    h = load_heuristic(f"{bad_file}:{name}")
    with pytest.raises(HeuristicValidationError, match=match):
        validate_heuristic(h, env)


def test_loading_errors(bad_file):
    with pytest.raises(HeuristicValidationError, match="TensorDictModuleBase"):
        load_heuristic(f"{bad_file}:NotAModule")
    with pytest.raises(ValueError, match="defines no"):
        load_heuristic(f"{bad_file}:Missing")
    with pytest.raises(FileNotFoundError):
        load_heuristic("/nope/none.py:X")
    with pytest.raises(ValueError, match="ClassName"):
        load_heuristic("no_colon_here")


def test_shipped_llm_example_loads_validates_and_succeeds(env):
    h = load_heuristic(EXAMPLE)
    validate_heuristic(h, env)
    r = evaluate_heuristic("FetchReach-v4", episodes=20, num_envs=10, source=EXAMPLE)
    assert r["variant"].startswith("user-LLMReachHeuristic-") and r["success"] >= 0.95


def test_module_path_source():
    h = load_heuristic("torchrl_sherpa.heuristics.strategies:PushHeuristic")
    assert h.num_conditions == 3


def test_module_sources_missing_or_loaded_at_run_time(tmp_path, monkeypatch):
    from torchrl_sherpa.heuristics.loading import check_heuristic_source

    check_heuristic_source("__main__:Mine")  # a class of the user's own script: loaded, no spec (find_spec raises)
    with pytest.raises(ValueError, match=r"no module 'no_such_package' can be imported here"):
        check_heuristic_source("no_such_package.sub:Mine")  # located, not imported
    with pytest.raises(ValueError, match=r"no module 'torchrl_sherpa\.no_such_sub' can be imported here"):
        check_heuristic_source("torchrl_sherpa.no_such_sub:Mine")  # its parent is imported: located at no cost
    (tmp_path / "userpkg_q").mkdir()
    (tmp_path / "userpkg_q" / "__init__.py").write_text("")
    (tmp_path / "needs_dep.py").write_text("import no_such_dependency_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    check_heuristic_source("userpkg_q.nosuch:Mine")  # its parent not imported yet: not run to check
    with pytest.raises(ValueError, match=r"no module 'userpkg_q\.nosuch' can be imported here"):
        load_heuristic("userpkg_q.nosuch:Mine")  # found when it is imported
    with pytest.raises(ModuleNotFoundError, match="no_such_dependency_xyz"):  # the user's own import: its traceback
        load_heuristic("needs_dep:Mine")
