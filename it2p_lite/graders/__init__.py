"""Graders for the lessons' exercises, one module a lesson (``lesson00`` ... ``lesson08``;
``common`` holds what they share). Each ``check_*`` takes the student's answer, compares it
with the package's reference, and either prints one pass line or raises ``AssertionError``
with a hint saying what is off. ``tests/test_checks_*.py`` prove that every check passes on
the reference answer and fails on planted errors. A notebook imports its lesson's module,
e.g. ``from it2p_lite.graders import lesson00 as checks``.
"""
