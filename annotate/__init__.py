"""dualres-annotate: fast/slow labels, failure/recovery windows and a sidecar per log."""
