"""Campaigns: many seeded offline flights drawn from a spec, run, tabulated, tuned."""
