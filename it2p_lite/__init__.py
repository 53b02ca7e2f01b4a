"""it2p-lite: Interactive Text2Pickup (Ahn et al., IROS 2018), rebuilt lesson by lesson.

Modules, in lesson order: ``data`` (00) · ``language`` (01) · ``lstm`` (02) ·
``hourglass``, ``train`` (03) · ``uncertainty``, ``baseline``, ``evaluate`` (04) ·
``questions`` (05) · ``simulator``, ``interact``, ``dialogue``, ``grounded``, ``ask_or_act``,
``panel`` (06) · ``robot``, ``scene``, ``demo`` (07) · around them ``weights`` (shipped
networks), ``predict``, ``bench``, ``fetch``, ``distributed`` (training over several
processes), ``checks`` (exercise graders) and ``cli`` (``python -m it2p_lite ...``).
"""
__version__ = "0.1.0"
