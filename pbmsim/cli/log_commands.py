"""Commands that read logs: replay, diff, check."""
