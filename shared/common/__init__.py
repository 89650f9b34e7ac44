"""Small things every block uses, written once: angle wrapping, atomic files."""
