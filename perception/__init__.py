"""shelfpick.perception."""
