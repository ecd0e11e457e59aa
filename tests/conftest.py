"""Shared pytest setup for rpt's tests (kept minimal: helpers live in the test modules that use them)."""
