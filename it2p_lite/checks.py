"""Graders for the lessons' exercises. Each ``check_*`` takes the student's answer,
compares it with the package's reference, and either prints a one-line pass message or
raises ``AssertionError`` saying what is off. ``tests/test_checks_*.py`` prove that every
check passes on the reference answer and fails on a planted wrong one.
"""
from __future__ import annotations


def passed(what: str) -> None:
    print(f"passed: {what}")


# ---- lesson 00: the task and the data

# ---- lesson 01: word embeddings

# ---- lesson 02: the LSTM

# ---- lesson 03: the hourglass and Text2Pickup

# ---- lesson 04: MC-dropout uncertainty
