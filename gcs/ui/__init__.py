"""Presentation: terminal tables (report), figures (plot) and the live map (web)."""
