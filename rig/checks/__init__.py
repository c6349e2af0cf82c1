"""Checks on the digital twin, run as ``python -m rig.checks.NAME``: do the methods find what the twin hides?"""
