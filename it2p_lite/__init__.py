"""it2p-lite: Interactive Text2Pickup (Ahn et al., IROS 2018), rebuilt lesson by lesson.

The package is a house of layers: a module imports only modules listed before it in
``LAYERS`` (``tests/test_layers.py`` checks every import, in functions too). What the
lessons build is at the top: lessons 00-05 are flat modules; the interactive half (06-07) and
the pick (08) are subpackages. Beside them: ``settings`` (the environment, read in one
place), ``infra`` (file checks, safe unpickling, image files, the cache, the shipped weights),
``fast`` (``predict``'s and ``bench``'s fast path: the folded decoder, the early stop),
``training``, ``app`` (the programs) and ``graders``.
"""
__version__ = "0.1.0"

#: Every module of the package, lowest first: a module may import only those before it.
LAYERS = (
    "settings",                         # the environment's IT2P_* variables, read in one place
    "infra.printable",                  # user-supplied text, safe to print
    "infra.files",                      # what a path is (a FIFO, a folder, a loop); digests
    "infra.safe_pickle",                # the reader of the question files' pickles (00)
    "infra.image_files",                # decoding image files as a viewer shows them (00)
    "infra.cache",                      # the disk cache
    "vocabulary",                       # 05: the questions, defined once
    "data",                             # 00: the dataset
    "heatmaps",                         # 00: targets as heatmaps, picks, success
    "language",                         # 01: tokens -> GloVe vectors
    "negation",                         # 07: what a person rules out ("not", "no")
    "reading",                          # 07: a typed command in the dataset's phrasing
    "lstm",                             # 02
    "hourglass",                        # 03: F_T
    "uncertainty", "baseline", "table",  # 04: MC dropout, the baseline, the paper's table
    "questions",                        # 05: F_Q
    "weights",                          # the shipped networks
    "interaction.simulator", "interaction.maps", "interaction.robot",  # 06-07
    "interaction.lookahead", "interaction.grounded", "interaction.choosers",
    "interaction.ask_or_act", "interaction.impossible", "interaction.exclusion",
    "interaction.relations", "interaction.policy",
    "interaction.dialogue", "interaction.negation_cases", "interaction.phrasing_cases",
    "interaction.evaluation", "interaction.panel",
    "fast.folded", "fast.early_stop", "fast.robot",  # predict's and bench's fast path
    "pick.kinematics", "pick.server", "pick.page", "pick.scene",  # 08
    "training.configs", "training.distributed", "training.map_cache", "training.calibration",
    "training.tasks", "training.loop",
    "app.arguments",                    # the programs' shared argument types
    "app.fetch", "app.check_data", "app.predict", "app.agreement", "app.calibrate",
    "app.train", "app.reproduce", "app.demo", "app.bench", "app.phrasing",
    "app.sandbox", "app.notebook_runner", "app.tampering", "app.submissions",  # grading a class
    "app.assignments", "app.release", "app.grade", "app.lesson_times", "app.site",
    "app.cli",                          # the dispatcher: python -m it2p_lite COMMAND
    "graders.common", *(f"graders.lesson{k:02d}" for k in range(9)),
)
