"""shelfpick.scenarios."""
