"""Studies beyond single ObjectNav episodes: ranking quality, MRID sequences, perception quality and data."""
