"""Perception: image features measured on camera images."""
