"""Tests of site_render/."""
