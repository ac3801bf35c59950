"""The dual-resolution policy: networks, losses, trainer and the Algorithm 1 evaluator."""
