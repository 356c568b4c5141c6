"""Scene descriptions that can be true: one place per object, the likeliest of those read true."""

from doremi_bt.detector import Verdict
from doremi_bt.plan import Constraint
from doremi_bt.replan import describe_scene
from doremi_bt.scene import consistent_scene, located_object

SENTENCES = [
    "The robot is holding red block",
    "The red block is on the brown block",
    "The red block is on the green block",
    "The red block is on the table",
    "The green block is on the table",
    "The brown block is on the table",
    "There is no obstacle in front",
]


def _seen(*answers):
    return [
        (Constraint(s), a if isinstance(a, Verdict) else Verdict(a >= 0.5, a))
        for s, a in zip(SENTENCES, answers, strict=True)
    ]


def test_of_an_objects_places_read_true_only_the_likeliest_holds():
    seen = _seen(0.1, 0.99, 0.94, 0.3, 0.97, 0.6, 0.8)
    assert [held for _, held in consistent_scene(seen)] == [False, True, False, False, True, True, True]
    # held and on the table both read Yes: the likelier one stays, whichever comes first
    seen = _seen(0.83, 0.0, 0.0, 0.84, 0.9, 0.9, 0.2)
    assert [held for _, held in consistent_scene(seen)][:4] == [False, False, False, True]
    seen = _seen(0.9, 0.0, 0.0, 0.6, 0.9, 0.9, 0.2)
    assert [held for _, held in consistent_scene(seen)][:4] == [True, False, False, False]


def test_answers_without_probabilities_and_sentences_that_place_nothing_pass_as_they_are():
    oracle = _seen(*(Verdict(v) for v in (False, True, True, False, True, True, False)))
    assert [held for _, held in consistent_scene(oracle)] == [False, True, True, False, True, True, False]
    assert located_object(Constraint("There is no obstacle in front")) is None
    assert located_object(Constraint("The robot is holding the box")) == "box"
    assert located_object(Constraint("The Box is on the sofa")) == "box"


class _Context:
    def __init__(self, answers):
        self.answers = answers

    def scene_constraints(self):
        return [Constraint(s) for s in SENTENCES]

    def ask(self, constraints, source="detector", purpose="(scene)"):
        return [Verdict(p >= 0.5, p) for p in self.answers]


def test_the_scene_description_the_planner_reads_places_each_block_once():
    feedback = describe_scene(_Context([0.1, 0.99, 0.94, 0.3, 0.97, 0.6, 0.8]), "detector")
    assert feedback is not None and feedback.source == "Scene description"
    assert feedback.text == (
        "the red block is on the brown block, the green block is on the table, "
        "the brown block is on the table, there is no obstacle in front"
    )


def test_the_robot_holds_one_thing_the_likeliest_of_the_holdings_left():
    sentences = [
        "The robot is holding red block",
        "The robot is holding blue block",
        "The blue block is on the table",
        "The robot is holding green block",
    ]
    seen = [
        (Constraint(s), Verdict(p >= 0.5, p)) for s, p in zip(sentences, (0.7, 0.9, 0.95, 0.6), strict=True)
    ]
    # blue is likelier on the table than held; of the holdings left, red beats green
    assert [held for _, held in consistent_scene(seen)] == [True, False, True, False]
    oracle = [(Constraint(s), Verdict(True)) for s in sentences[:2]]  # no probabilities: taken as given
    assert [held for _, held in consistent_scene(oracle)] == [True, True]


def test_what_the_node_judged_holding_holds_in_its_scene_description_too():
    # "holding red" read hedged (0.3) but taken as holding by the step's check; "red on the table"
    # read Yes. The description must not tell the planner the red block lies on the table.
    answers = [0.3, 0.0, 0.0, 0.9, 0.97, 0.96, 0.8]
    alone = describe_scene(_Context(answers), "detector")
    assert alone is not None and "the red block is on the table" in alone.text
    judged = describe_scene(_Context(answers), "detector", [("the robot is holding red block", True)])
    assert judged is not None
    assert judged.text == (
        "the robot is holding red block, the green block is on the table, "
        "the brown block is on the table, there is no obstacle in front"
    )
    # judged not holding: the detector's own reading stands
    unjudged = describe_scene(_Context(answers), "detector", [("The robot is holding red block", False)])
    assert unjudged == alone


def test_inner_monologue_hears_one_story_when_its_check_takes_a_hedged_hold_as_holding(ticks):
    from doremi_bt.testing import ScriptedDetector, make_symbolic_episode

    plan = """
(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""
    unsure = Verdict(False, 0.3, hedged=True)
    script = {"The robot is holding red block": [unsure] * 99, "The red block is on the table": [0.9] * 99}
    detector = ScriptedDetector(
        {k: [v if isinstance(v, Verdict) else Verdict(True, v) for v in vs] for k, vs in script.items()}
    )
    episode = make_symbolic_episode(plan, strategy="inner-monologue", detector=detector)
    ticks(episode, 40)
    first = episode.events.of_kind("replan")[0]
    assert "[Success detector: the robot is holding red block]" in first["feedback"]
    scene = next(f for f in first["feedback"] if f.startswith("[Scene description"))
    assert "the robot is holding red block" in scene and "the red block is on the table" not in scene
