"""The project's own tests: `pytest tests` (make test). Folders mirror the packages they test."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]   # the checkout under test
