"""Metrics: STSU's M-F / Detect / C-F, a strict one-to-one variant, what they share, and the paired bootstrap."""
