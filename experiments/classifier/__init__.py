"""The shipped part-graph classifier: training (``python -m experiments.classifier``) and its
evaluation (``python -m experiments.classifier.evaluate``)."""
