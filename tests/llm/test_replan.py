"""Replanning replies: parsed as strictly as plans, recorded for the manipulation tasks."""

import pytest

from modeground.errors import InputError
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
