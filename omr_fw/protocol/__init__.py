"""Everything that crosses the CAN bus: the DBC, frame codecs, E2E protection, bus load."""
