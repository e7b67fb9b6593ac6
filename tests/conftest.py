"""Test-run settings: Hypothesis explores a fixed sequence of examples, so every run (CI too) repeats."""

from hypothesis import settings

settings.register_profile("repeatable", derandomize=True, print_blob=True)
settings.load_profile("repeatable")
