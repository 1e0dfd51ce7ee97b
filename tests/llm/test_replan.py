"""Replanning replies: parsed as strictly as plans, recorded for the manipulation tasks."""

import pytest

from modeground.errors import InputError, LLMError
from modeground.llm.parse import ReplyError
from modeground.llm.planner import LLMConfig
from modeground.llm.replan import Replanner, parse_resume, recorded_reply, replan_messages
from modeground.spec import Mode, TaskSpec

LIFT = TaskSpec(modes=(Mode("reach", "Reach the cube"), Mode("lift", "Grasp and lift it"), Mode("hold", "Hold it")),
                transitions=((0, 1), (1, 2)), task="lift the cube from the table")


@pytest.mark.parametrize("reply", [
    "<resume>\nresume = {'id': 1, 'reason': 'dropped'}\n</resume>",
    "Sure. The cube fell.\n```json\n<resume>{\"id\": \"1\", \"reason\": \"dropped\"}</resume>\n```",
    "<resume>\n{'step': 1, 'reason': 'dropped',}  # reach again\n</resume>",
    "<resume> 1 </resume>",
])
def test_good_and_sloppy_replies_give_the_step(reply):
    assert parse_resume(reply, 3).mode == 0


@pytest.mark.parametrize("reply, message", [
    ("resume from step 1", "no <resume> section"),
    ("<resume>{'id': 4}</resume>", "not in the plan"),
    ("<resume>[1, 2]</resume>", "expected one"),
    ("<resume>{'reason': 'dropped'}</resume>", "no 'id'"),
    ("<resume>{'id': 'reach'}</resume>", "step ids are integers"),
])
def test_ambiguous_replies_are_refused_with_the_reason(reply, message):
    with pytest.raises(ReplyError, match=message):
        parse_resume(reply, 3)


def test_the_prompt_gives_the_plan_the_setback_and_the_observation():
    user = replan_messages(LIFT, 1, 0, "the gripper is open")[1]["content"]
    assert "<task>lift the cube from the table</task>" in user
    assert "step 2 (Grasp and lift it)" in user and "step 1\n(Reach the cube)" in user
    assert "Observed: the gripper is open." in user


def test_recorded_replies_cover_every_setback_of_the_shipped_tasks():
    for task, modes in (("lift the cube from the table", 3), ("move the can from tray 1 to tray 2", 3),
                        ("fit the square nut onto the square peg", 4)):
        for previous in range(modes):
            for current in range(previous):
                reply, _ = recorded_reply(task, previous, current)
                assert 0 <= parse_resume(reply, modes).mode <= previous


def test_the_recorded_replanner_answers_and_names_a_missing_task():
    assert Replanner(LIFT, LLMConfig())(1, 0, None)[0] == 0
    other = TaskSpec.chain(3, task="stack the blocks")
    with pytest.raises(InputError, match="no recorded replanning replies for the task 'stack the blocks'"):
        Replanner(other, LLMConfig())(1, 0, None)


class Scripted:
    """A live backend whose replies are given in advance; ``seen`` keeps each prompt."""

    name, model, live = "scripted", "test", True

    def __init__(self, replies):
        self.replies, self.seen = list(replies), []

    def complete(self, messages):
        self.seen.append(messages)
        return self.replies.pop(0)


def test_a_live_model_is_asked_again_with_the_parsers_error_then_refused(monkeypatch, tmp_path):
    backend = Scripted(["step one", "<resume>{'id': 1}</resume>"])
    monkeypatch.setattr(LLMConfig, "make_backend", lambda self: backend)
    replanner = Replanner(LIFT, LLMConfig(backend="openai", cache_dir=str(tmp_path)))
    assert replanner(1, 0, None)[0] == 0
    repair = backend.seen[1][-1]["content"]
    assert "no <resume> section" in repair and "Write the <resume> section again" in repair
    stubborn = Scripted(["no", "still no", "never"])
    monkeypatch.setattr(LLMConfig, "make_backend", lambda self: stubborn)
    with pytest.raises(LLMError, match="gave no usable <resume> section: the reply has no <resume> section"):
        Replanner(LIFT, LLMConfig(backend="openai", cache_dir=str(tmp_path / "other")))(2, 0, None)
    assert len(stubborn.seen) == 3  # the reply and two repairs
