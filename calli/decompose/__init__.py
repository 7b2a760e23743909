"""Stage 1: glyph image → ordered strokes (calli.strokes v1)."""
