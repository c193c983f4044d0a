"""Demos in and out in the field's formats."""
