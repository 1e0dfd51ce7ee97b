"""The reply parser on a corpus of realistic replies: good, sloppy and broken ones."""

import numpy as np
import pytest

from modeground.llm.parse import ReplyError, parse_reply
from modeground.llm.recordings import load_recordings

CAN_FEATURES = ["can_pos", "can_quat", "can_to_robot0_eef_pos", "can_to_robot0_eef_quat",
                "robot0_eef_pos", "robot0_eef_quat", "gripper_state"]

PLAN3 = """<plan>
steps = [{'id': 1, 'desc': 'Reach the can'},
         {'id': 2, 'desc': 'Grasp and carry the can'},
         {'id': 3, 'desc': 'Release the can over tray 2'}]
</plan>"""
FEAS3 = """<feasibility>
feasibility = {
  (1, 2): True,   # after reaching the can, we can directly close the gripper
  (1, 3): False,  # after reaching the can, we can't release it over tray 2
  (2, 3): True,   # a carried can can be released
}
</feasibility>"""
FEATURES3 = """<selected_features>
features = ['can_to_robot0_eef_pos', 'robot0_eef_pos', 'gripper_state']
</selected_features>"""
GOALS3 = """<goal>
goals = [
  {'id': '1', 'feature': 'can_to_robot0_eef_pos'},
  {'id': '2', 'feature': 'robot0_eef_pos'},
  {'id': '3', 'feature': 'robot0_eef_pos'},
]
</goal>"""
PAPER_STYLE = "\n\n".join([PLAN3, FEAS3, FEATURES3, GOALS3])
CHAIN3 = np.array([[0, 0, -1], [0, 0, 0], [0, 0, 0]])
GOAL_NAMES = ("can_to_robot0_eef_pos", "robot0_eef_pos", "robot0_eef_pos")

GOOD = {
    "paper_style": PAPER_STYLE,
    "json_in_fences": """Sure! Here is the plan in JSON.
```json
<plan>
{"steps": [{"id": "1", "desc": "Reach the can"}, {"id": "2", "desc": "Grasp and carry the can"},
           {"id": "3", "desc": "Release the can over tray 2"}]}
</plan>
<feasibility>
{"(1, 2)": true, "(1, 3)": false, "(2, 3)": true}
</feasibility>
<selected_features>
{"features": ["can_to_robot0_eef_pos", "robot0_eef_pos", "gripper_state"]}
</selected_features>
<goal>
[{"id": "1", "feature": "can_to_robot0_eef_pos"}, {"id": "2", "feature": "robot0_eef_pos"},
 {"id": "3", "feature": "robot0_eef_pos"}]
</goal>
```""",
    "double_quotes_trailing_commas": PAPER_STYLE.replace("'", '"').replace("}]", "},]").replace("']", "',]"),
    "prose_and_tags_named_in_prose": "I will put the plan in <plan></plan> and the rest in the other tags "
                                     "(<goal> last).\n\n" + PAPER_STYLE + "\n\nLet me know if you need more detail!",
    "example_echoed_then_answer": PAPER_STYLE.replace("Reach the can", "Reach the plate") + "\n\nNow the real answer:\n"
                                  + PAPER_STYLE,
    "string_keys_arrow": PAPER_STYLE.replace(FEAS3, "<feasibility>\n{'1->2': 'yes', '1->3': 'no', '2->3': 'yes'}\n"
                                                    "</feasibility>"),
    "list_of_triples": PAPER_STYLE.replace(FEAS3, "<feasibility>\nfeasibility = [[1, 2, true], [1, 3, false], "
                                                  "[2, 3, true]]\n</feasibility>"),
    "nested_dict": PAPER_STYLE.replace(FEAS3, "<feasibility>\n{1: {2: True, 3: False}, 2: {3: True}}\n</feasibility>"),
    "records": PAPER_STYLE.replace(FEAS3, "<feasibility>\n[{'from': 1, 'to': 2, 'feasible': True}, "
                                          "{'from': 2, 'to': 3, 'feasible': True}]\n</feasibility>"),
    "plan_as_strings_goals_as_dict": PAPER_STYLE.replace(PLAN3, "<plan>\n['Reach the can', 'Grasp and carry the can', "
                                                                "'Release the can over tray 2']\n</plan>")
                                                .replace(GOALS3, "<goal>\n{1: 'can_to_robot0_eef_pos', "
                                                                 "2: 'robot0_eef_pos', 3: 'robot0_eef_pos'}\n</goal>"),
    "ids_from_zero": PAPER_STYLE.replace("'id': 1", "'id': 0").replace("'id': 2", "'id': 1").replace("'id': 3", "'id': 2")
                                .replace("(1, 2)", "(0, 1)").replace("(1, 3)", "(0, 2)").replace("(2, 3)", "(1, 2)")
                                .replace("'1'", "'0'").replace("'2'", "'1'").replace("'3'", "'2'"),
    "brackets_in_prose": PAPER_STYLE.replace("<plan>\n", "<plan>\nThe steps (in order) are:\n"),
    "upper_case_tags": PAPER_STYLE.replace("<plan>", "<PLAN>").replace("</plan>", "</PLAN>"),
    "truncated_goal": PAPER_STYLE.replace("</goal>", ""),
    "paper_stray_quotes": PAPER_STYLE.replace(FEATURES3, "<selected_features>\nfeatures = [ 'can_to_robot0_eef_pos', "
                                                         "'robot0_eef_pos' ,\n' 'gripper_state'']\n</selected_features>"),
    "goal_feature_not_selected": PAPER_STYLE.replace("'robot0_eef_pos', 'gripper_state']", "'gripper_state']"),
}


@pytest.mark.parametrize("name", sorted(GOOD))
def test_good_and_sloppy_replies_give_the_chain(name):
    parsed = parse_reply(GOOD[name], CAN_FEATURES, task="move the can")
    spec = parsed.spec
    assert spec.num_modes == 3
    np.testing.assert_array_equal(spec.feasibility_matrix(), CHAIN3)
    assert spec.allow_reversal and spec.task == "move the can"
    assert spec.goals == GOAL_NAMES
    assert set(spec.features) == {"can_to_robot0_eef_pos", "robot0_eef_pos", "gripper_state"}
    if name != "plan_as_strings_goals_as_dict":
        assert spec.modes[0].description == "Reach the can" and spec.modes[0].name == "reach_can"


def test_notes_report_what_was_assumed():
    records = parse_reply(GOOD["records"], CAN_FEATURES).notes
    assert any("not given, taken as infeasible: (1, 3)" in n for n in records)
    assert any("not a clean literal" in n for n in parse_reply(GOOD["paper_stray_quotes"], CAN_FEATURES).notes)
    assert any("'robot0_eef_pos' of step 2 was not selected" in n
               for n in parse_reply(GOOD["goal_feature_not_selected"], CAN_FEATURES).notes)


def test_backward_pairs_turn_off_default_reversals():
    feasibility = ("<feasibility>\n{(1, 2): True, (1, 3): False, (2, 3): True, (2, 1): True, (3, 1): False}\n"
                   "</feasibility>")
    parsed = parse_reply(PAPER_STYLE.replace(FEAS3, feasibility), CAN_FEATURES)
    assert not parsed.spec.allow_reversal
    assert parsed.spec.edges() == {(0, 1), (1, 2), (1, 0)}
    assert any("(3, 2)" in n for n in parsed.notes)  # the backward pair it did not give
    np.testing.assert_array_equal(parsed.spec.feasibility_matrix(), [[0, 0, -1], [0, 0, 0], [-2, -2, 0]])


def test_a_reply_is_never_run(tmp_path):
    marker = tmp_path / "ran"
    reply = PAPER_STYLE.replace(FEATURES3, f"<selected_features>\n__import__('os').system('touch {marker}')\n"
                                           "</selected_features>")
    with pytest.raises(ReplyError):
        parse_reply(reply.replace("gripper_state", "x"), CAN_FEATURES)
    assert not marker.exists()


BROKEN = {
    "no_plan": (PAPER_STYLE.replace(PLAN3, "Here are the steps: reach, grasp, release."),
                "the reply has no <plan> section"),
    "duplicate_ids": (PAPER_STYLE.replace("'id': 3", "'id': 2"), "uses the step id 2 more than once"),
    "gap_in_ids": (PAPER_STYLE.replace("'id': 3", "'id': 4"), "step ids [1, 2, 4] are not contiguous from 1"),
    "unknown_step_in_pair": (PAPER_STYLE.replace("(2, 3): True", "(2, 5): True"),
                             "the <feasibility> section names step 5, which is not in the plan (steps 1..3)"),
    "feature_not_available": (PAPER_STYLE.replace("'gripper_state']", "'can_velocity']"),
                              "selects 'can_velocity', which is not an available feature"),
    "goal_unknown_step": (PAPER_STYLE.replace("{'id': '3', 'feature'", "{'id': '7', 'feature'"),
                          "the <goal> section names step 7, which is not in the plan"),
    "goal_missing_step": (PAPER_STYLE.replace("  {'id': '3', 'feature': 'robot0_eef_pos'},\n", ""),
                          "the <goal> section has no goal for step(s) 3"),
    "unreachable_goal": (PAPER_STYLE.replace("(2, 3): True", "(2, 3): False"),
                         "gives no path from step 1 ('Reach the can') to the last step 3"),
    "plan_is_prose": (PAPER_STYLE.replace(PLAN3, "<plan>First reach the can, then grasp it.</plan>"),
                      "the <plan> section is not a Python or JSON literal: 'First reach the can, then grasp it.'"),
    "odd_flag": (PAPER_STYLE.replace("(1, 3): False", "(1, 3): 'maybe'"),
                 "the <feasibility> pair (1, 3) is 'maybe'; expected True or False"),
    "contradiction": (PAPER_STYLE.replace("(2, 3): True,", "(2, 3): True, (2, 3): False,"),
                      "gives the pair (2, 3) as both True and False"),
    "goal_not_a_feature": (PAPER_STYLE.replace("{'id': '1', 'feature': 'can_to_robot0_eef_pos'}",
                                               "{'id': '1', 'feature': 'can_grasp_pose'}"),
                           "the <goal> for step 1 is 'can_grasp_pose', which is not an available feature"),
    "step_without_desc": (PAPER_STYLE.replace("'desc': 'Reach the can'", "'note': 'Reach the can'"),
                          "has no 'desc'"),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_replies_are_rejected_with_the_offending_part(name):
    reply, message = BROKEN[name]
    with pytest.raises(ReplyError) as err:
        parse_reply(reply, CAN_FEATURES)
    assert message in str(err.value)


def test_recorded_nav_plans_match_the_nav_spec():
    from modeground.domains.nav.generator import generate_task

    for recording in (r for r in load_recordings() if r.name.startswith("nav_")):
        spec = parse_reply(recording.reply, recording.features).spec
        expected = generate_task(spec.num_modes, seed=0).spec()
        np.testing.assert_array_equal(spec.feasibility_matrix(), expected.feasibility_matrix())
        assert spec.features == ("x", "y")


def test_every_shipped_recording_parses():
    names = {r.name for r in load_recordings()}
    assert names == {"nav_3_modes", "nav_4_modes", "nav_5_modes", "lift", "can", "square", "pick-place-v3",
                     "assembly-v3", "hammer-v3"}
    for recording in load_recordings():
        assert parse_reply(recording.reply, recording.features).spec.num_modes >= 3
