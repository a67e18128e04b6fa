"""Datasets on disk: the twin's run format, YOLO-seg export, loaders."""
