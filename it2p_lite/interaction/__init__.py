"""The interactive half, lessons 06 (the paper's loop) and 07 (beyond it), in layers:
``simulator`` (the paper's answering human, and a truthful one), ``maps`` (what F_T's maps
say), ``robot`` (F_T on one scene), ``lookahead`` and ``grounded`` (two question choosers'
inner workings), ``choosers`` (every chooser as an object), ``ask_or_act`` (calibrated
acting), ``impossible`` (refusing a colour no block has), ``exclusion`` (what a "no" or a
"not" rules out), ``policy`` (the robot's one policy), ``dialogue`` (a case played out: the
interactive loop), ``negation_cases`` (people who say no), ``evaluation`` (the table's
interactive rows) and ``panel`` (a person drives it)."""
