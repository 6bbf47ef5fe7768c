"""Scenario generators (rtplan.scenarios.random)."""
