"""Tools for the stand-in only: fault injection, random scenes and their truth."""
