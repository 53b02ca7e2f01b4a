"""The fast inference path of ``predict`` and ``bench``, beside the lessons' plain one: F_T's
top-down path folded into fewer, larger operations (``fused``, handed to ``Robot`` as its
``decoder``) and the early stop of MC dropout when more samples would not change the policy's
decision (``quick``, its ``early_stop``). No lesson module imports it."""
