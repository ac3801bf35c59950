"""Rerun views of logs, annotations and rollouts.

Rerun's SDK logs a failed write of a saved recording (its writer thread; a full disk) in lines
of its own, which repeat what ``dualres-viz`` reports in one (``sinks.Output.close_recording``);
they are turned off here, before rerun is imported and reads ``RUST_LOG`` (a ``RUST_LOG`` the
user set wins; every other Rerun warning stays on).
"""

import os

os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd=off,re_sdk::recording_stream=off")
