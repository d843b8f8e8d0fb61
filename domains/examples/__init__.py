"""PPDDL examples bundled with the package (``stamp ssp --example``)."""

from pathlib import Path

DELICATE_CANS = Path(__file__).with_name("delicate_cans.pddl")
