"""The fast inference path of ``predict`` and ``bench``, beside the lessons' plain one:
``robot.FastRobot`` (lesson 06's ``Robot`` with an early stop, a folded decoder and several
commands in one batch), F_T's top-down path folded into fewer, larger operations (``folded``:
its ``decoder``) and MC dropout stopped early when more samples would not change the policy's
decisions (``early_stop``: its ``early_stop`` rule). No lesson module imports it."""
