"""Per-tick control laws (section 3, eq. 17-25, docs/paper-reading.md §7-8) and the one control step."""
