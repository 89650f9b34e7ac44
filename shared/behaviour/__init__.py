"""The behaviour block: path windows, labels, datasets, the networks, training, the classifier and its calibration,
live reconstruction, real tracks."""
