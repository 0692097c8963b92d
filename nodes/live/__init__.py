"""Live mode inputs: MIDI sources (midi), controller mappings to DanceDJ actions (controller),
MIDI learn (learn) and a scripted demo performance recorded as MIDI (demo).

Seed chapter 5, sections 5.3 (the controller, table 5.1) and 5.5 (the live system). The
modules are plain classes and functions; ``nodes.py`` declares the live nodes over them.
"""
