"""The programs around the course, the top layer: one module a program, each owning its
arguments (``add_arguments``) and its run (``main``): ``demo``, ``reproduce``, ``train``,
``calibrate``, ``predict``, ``bench``, ``release``, ``grade``, ``lesson_times``, ``site``,
``check_data``, ``fetch``; ``cli`` dispatches ``python -m it2p_lite COMMAND`` to them."""
