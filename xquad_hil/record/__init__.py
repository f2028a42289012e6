"""Recordings (the only rerun import), replay of tlogs, figures, FlightGear output."""
