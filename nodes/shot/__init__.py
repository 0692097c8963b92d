"""Shots: a character that sings and dances, composed as USD layers (rig, face, body, song)."""
