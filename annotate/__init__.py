"""dualres-annotate and dualres-export: labels and training shards."""
