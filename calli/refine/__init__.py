"""Stage 2: coarse strokes → tool-aware trajectory (calli.trajectory v1)."""
