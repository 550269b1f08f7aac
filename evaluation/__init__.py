"""Scenario evaluation: run scenarios through the stack, score them as the report did, draw them."""
