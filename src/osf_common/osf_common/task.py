"""The pushing task every part of the graph defaults to: the appendix's three objects, and
50 actions an episode (appendix section 8), so results compare across runs and packages."""

TASK_OBJECTS = ("003_cracker_box", "006_mustard_bottle", "010_potted_meat_can")
EPISODE_ACTIONS = 50
