"""``pbmsim render``: a run drawn from its log alone, as a video (MP4, GIF), a picture (PNG) or a
self-contained HTML player. Optional: ``pip install "pbmsim[render]"`` (Pillow, and
imageio-ffmpeg for MP4, which brings its own ffmpeg)."""
