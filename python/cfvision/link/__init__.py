"""The Link interface the mission flies through, and its cflib implementation."""
