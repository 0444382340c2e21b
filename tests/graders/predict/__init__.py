"""Tests of graders/predict/."""
