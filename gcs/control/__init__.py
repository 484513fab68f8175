"""Per-tick control laws (section 3, eq. 17-25, NOTES 7-8) and the one control step."""
