"""ROS 2 bag support (placeholder: converters are registered by the ROS 2 ingest work)."""
