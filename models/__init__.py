"""shelfpick.models."""
