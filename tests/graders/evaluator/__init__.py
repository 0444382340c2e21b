"""Tests of graders/evaluator/."""
