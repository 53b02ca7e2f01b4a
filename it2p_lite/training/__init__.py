"""Training, lessons 03-06: ``configs`` (what decides a run), ``tasks`` (one a network),
``map_cache`` (F_T's maps and features kept on disk), ``calibration`` (ask-or-act's
threshold), ``distributed`` (torchrun) and ``loop`` (the loop, checkpoints, shipping)."""
