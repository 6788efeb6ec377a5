"""Shared paths for the Python tests (run by ./scripts/test.sh after the
Rust tests; the extension must be built and installed first)."""

import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture
def quick_suite():
    return REPO / "suites" / "quick.yaml"
