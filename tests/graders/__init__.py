"""Tests of graders/."""
