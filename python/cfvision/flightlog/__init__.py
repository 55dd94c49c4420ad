"""Flight logs (CSV per tick, summary JSON) and their plots."""
