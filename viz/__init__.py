"""Rerun views of logs, annotations and rollouts."""
