"""The water-oscillator instrument: gestures, water waves, sound and the viser web UI.

Built in the app issue; the tracker it drives is the `tracker` package.
"""
