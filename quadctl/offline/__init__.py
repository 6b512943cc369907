"""Offline runs in one process: simulate (scenarios), metrics (SPEC §3), report (plots)."""
