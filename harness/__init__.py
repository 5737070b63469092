"""Harness: runs scenes, logs tests to MCAP, identifies, scores and diagnoses."""
