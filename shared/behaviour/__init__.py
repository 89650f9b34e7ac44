"""The behaviour block: path windows, labels, datasets, the networks, training, the classifier, live reconstruction, real tracks."""
