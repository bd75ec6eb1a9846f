"""Overrides merged into a table: the rule of ``Scenario.updated`` and of campaign variants."""

from __future__ import annotations


def deep_merge(base: dict, changes: dict) -> dict:
    """A copy of ``base`` with ``changes`` merged in: tables merge key by key, any other value
    (numbers, strings, lists) replaces. ``base`` is not modified."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out
