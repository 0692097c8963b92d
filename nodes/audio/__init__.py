"""Audio: decoding and checking (io), singing-voice features (features), song information
from a MIDI score or the audio (song), and the min-max normaliser (normalize)."""
