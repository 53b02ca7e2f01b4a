"""The programs around the course, the top layer: ``cli`` (``python -m it2p_lite ...``),
``demo``, ``reproduce``, ``predict``, ``bench``, ``calibrate`` and ``fetch``."""
