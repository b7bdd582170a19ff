"""Figures and reports for people: what a result looks like, next to its numbers."""
