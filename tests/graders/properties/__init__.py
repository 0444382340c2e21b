"""Tests of graders/properties/."""
