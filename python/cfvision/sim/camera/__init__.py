"""The on-board camera: the scene it sees, the renderer, the analog video link, the frames,
and their AI-deck WiFi stream."""
