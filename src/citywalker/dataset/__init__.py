"""Datasets on disk, training samples, feature cache and expert-data readers."""
