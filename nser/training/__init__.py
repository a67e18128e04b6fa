"""Training runners: Lightning (splitter, student) and ultralytics (YOLO)."""
