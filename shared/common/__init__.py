"""The lowest layer: small helpers every block may use (stdlib and numpy only; imports nothing from shared)."""
