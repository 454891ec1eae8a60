"""Offline studies: accuracy against pixel size, and the seed paper's figures, corrected."""
