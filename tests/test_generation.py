"""The LLM heuristic-generation loop against a fake OpenAI-compatible server on 127.0.0.1."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from torchrl_sherpa.heuristics.cards import CARDS, build_prompt, task_card
from torchrl_sherpa.heuristics.generation import GenerationError, LLMError, extract_code, generate_heuristic

ROOT = Path(__file__).resolve().parents[1]
GOOD = (ROOT / "examples" / "llm_reach_heuristic.py").read_text()


def block(code: str) -> str:
    return f"Here is the heuristic:\n```python\n{code}\n```\n"


WEAK = block('''
import torch
from torchrl_sherpa.heuristics import Heuristic, exclusive

class SlowReach(Heuristic):
    condition_names = ("at_goal",)
    action_dim = 4

    def conditions(self, observation, goal):
        return exclusive([(observation[..., :3] - goal[..., :3]).norm(dim=-1) < 0.05])

    def act(self, observation, goal, conditions):
        move = (0.3 * (goal[..., :3] - observation[..., :3])).clamp(-0.02, 0.02)
        return torch.cat([move, torch.zeros_like(move[..., :1])], -1)
''')
WRONG_SHAPE = block('''
import torch
from torchrl_sherpa.heuristics import Heuristic, exclusive

class TwoDims(Heuristic):
    condition_names = ("c",)
    def conditions(self, observation, goal):
        return exclusive([observation[..., 0] > 1e9])
    def act(self, observation, goal, conditions):
        return torch.zeros(*observation.shape[:-1], 2)
''')
ENDLESS = block('''
import torch
from torchrl_sherpa.heuristics import Heuristic, exclusive

class Forever(Heuristic):
    condition_names = ("c",)
    def conditions(self, observation, goal):
        return exclusive([observation[..., 0] > 1e9])
    def act(self, observation, goal, conditions):
        while True:
            pass
''')


class FakeLLM:
    """A scripted chat-completions endpoint: each request gets the next item of ``script``
    (``str``: the answer; ``("status", code)``; ``("sleep", seconds)``); requests are kept."""

    def __init__(self, script):
        self.script, self.requests = list(script), []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append(body)
                item = outer.script.pop(0)
                if isinstance(item, tuple) and item[0] == "sleep":
                    time.sleep(item[1])
                    item = "too late"
                if isinstance(item, tuple) and item[0] == "status":
                    self.send_response(item[1])
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()
                    self.wfile.write(json.dumps({"error": {"message": "scripted failure"}}).encode())
                    return
                reply = {"id": "x", "object": "chat.completion", "created": 0, "model": body["model"],
                         "choices": [{"index": 0, "finish_reason": "stop",
                                      "message": {"role": "assistant", "content": item}}],
                         "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}}
                data = json.dumps(reply).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                try:
                    self.wfile.write(data)
                except BrokenPipeError:
                    pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def fake_llm():
    servers = []

    def make(script):
        servers.append(FakeLLM(script))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


def test_every_feedback_path_leads_to_the_good_heuristic(fake_llm, tmp_path):
    llm = fake_llm(["Sorry, I cannot write code.", block("class Broken(Heuristic):\n    def act(self:\n"),
                    WRONG_SHAPE, ENDLESS, WEAK, block(GOOD)])
    result = generate_heuristic("FetchReach-v4", "fake-model", base_url=llm.url, rounds=6, episodes=10,
                                out=tmp_path, target_success=0.9, trial_timeout=45)
    stages = [r["result"]["stage"] for r in result["rounds"]]
    assert stages == ["no_code", "syntax", "validate", "timeout", "ok", "ok"]
    assert result["rounds"][4]["success"] < 0.9 <= result["rounds"][5]["success"] == result["success"]
    assert result["best"] == str(tmp_path / "LLMReachHeuristic.py") and result["class_name"] == "LLMReachHeuristic"
    assert Path(result["best"]).read_text().strip() == GOOD.strip()  # saved as written
    assert not (tmp_path / "SlowReach.py").exists() and not list(tmp_path.glob(".round*"))
    # what the model was told after each round
    told = [req["messages"][-1]["content"] for req in llm.requests[1:]]
    assert "no ```python code block" in told[0]
    assert "does not parse" in told[1] and "line" in told[1]
    assert "validate stage" in told[2] and "shape" in told[2]
    assert "did not finish within 45 s" in told[3]
    assert "% success over 10 episodes" in told[4] and "closest goal distance" in told[4] and "Improve it" in told[4]
    assert llm.requests[0]["messages"][0]["content"].startswith("You write a rule-based controller")
    log = json.loads((tmp_path / "FetchReach-v4_superior_generation.json").read_text())
    assert log["status"] == "done" and len(log["rounds"]) == 6
    assert all(r["prompt"] and r["answer"] is not None for r in log["rounds"])
    assert log["rounds"][5]["ci95"][0] <= log["rounds"][5]["success"] <= log["rounds"][5]["ci95"][1]


def test_the_generated_file_trains(fake_llm, tmp_path):
    llm = fake_llm([block(GOOD)])
    result = generate_heuristic("FetchReach-v4", "m", base_url=llm.url, rounds=1, episodes=10, out=tmp_path / "h")
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "sherpa_sac.py"), "env.task=FetchReach-v4",
         f"heuristic.source={result['best']}:{result['class_name']}", "collector.total_frames=200",
         "collector.learning_starts=100", "replay_buffer.batch_size=32", "replay_buffer.size=10000",
         "network.hidden=[32]", "network.obs_norm_episodes=1", "eval.every_frames=100", "eval.episodes=2",
         "eval.num_envs=2", "progress_bar=false", "logger.backend=none", f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "heuristic 100.0%" in out.stdout


def test_the_inferior_variant_must_do_worse_than_the_built_in(fake_llm, tmp_path):
    llm = fake_llm([block(GOOD), WEAK])
    result = generate_heuristic("FetchReach-v4", "m", base_url=llm.url, rounds=2, episodes=10, out=tmp_path,
                                variant="inferior")
    assert "SIMPLIFIED" in llm.requests[0]["messages"][0]["content"]
    first, second = result["rounds"]
    assert first["success"] == 1.0 and "clearly worse than the reference" in first["feedback"]
    assert result["class_name"] == "SlowReach" and second["success"] < 1.0
    assert not (tmp_path / "LLMReachHeuristic.py").exists()


@pytest.mark.parametrize("failure,match", [(("status", 500), "HTTP 500"), (("sleep", 4), "did not answer in time")])
def test_an_endpoint_failure_is_a_clear_error_and_leaves_no_best_file(fake_llm, tmp_path, failure, match):
    llm = fake_llm([failure])
    with pytest.raises(LLMError, match=match):
        generate_heuristic("FetchReach-v4", "m", base_url=llm.url, rounds=2, episodes=4, out=tmp_path, timeout=1)
    assert [p.name for p in tmp_path.iterdir()] == ["FetchReach-v4_superior_generation.json"]
    assert json.loads((tmp_path / "FetchReach-v4_superior_generation.json").read_text())["status"] == "endpoint failed"


def test_bad_input_is_refused_before_any_call(tmp_path, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(GenerationError, match="Unknown task 'FetchFly-v0'"):
        generate_heuristic("FetchFly-v0", "m", base_url="http://127.0.0.1:9/v1", out=tmp_path)
    with pytest.raises(GenerationError, match="No API key and no llm.base_url"):
        generate_heuristic("FetchReach-v4", "m", out=tmp_path)
    with pytest.raises(GenerationError, match="rounds=0"):
        generate_heuristic("FetchReach-v4", "m", base_url="http://127.0.0.1:9/v1", rounds=0, out=tmp_path)
    (tmp_path / "file").write_text("")
    with pytest.raises(GenerationError, match="is not writable"):
        generate_heuristic("FetchReach-v4", "m", base_url="http://127.0.0.1:9/v1", out=tmp_path / "file" / "out")


def test_every_task_has_a_card_and_the_prompt_prints():
    from torchrl_sherpa.envs import TASKS

    assert set(CARDS) == set(TASKS)
    for task in TASKS:
        assert f"Episodes last {TASKS[task].max_episode_steps} steps" in task_card(task)
        assert "exclusive" in build_prompt(task)
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / "generate_heuristic.py"), "--print-prompt",
                          "env.task=PandaPush-v3"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Task PandaPush-v3" in out.stdout and "observation[..., 6:9]: block position" in out.stdout
    assert extract_code("no code") is None
