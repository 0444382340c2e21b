"""Tests of graders/instructor/."""
