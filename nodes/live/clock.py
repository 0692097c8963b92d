"""Follow a DJ's tempo and beat from MIDI clock (seed section 5.3: the DJ's software sends
tempo and beat to DanceDJ; the seed used Ableton Link, this is the MIDI-clock source).

MIDI clock is a stream of realtime messages: ``clock`` (0xF8) 24 times per quarter note,
``start`` (0xFA: play from the song's start), ``stop`` (0xFC), ``continue`` (0xFB: play on
from where it stopped) and ``songpos`` (0xF2: the position in sixteenth notes, 6 pulses
each, sent while stopped). The MIDI 1.0 spec puts the song position of a (re)start on the
*first clock after* ``start``/``continue``: that pulse is beat 0 after a start, beat
``songpos / 4`` after a song position and a continue.

Tempo. Sockets and ports stamp each message on arrival (their reader threads, to a fraction
of a millisecond) and ``live.midi_clock`` feeds those stamps. A source that does not stamp
leaves only the frame that polled a message (16.7 ms at 60 fps) while pulses are 20.8 ms apart
at 120 BPM: the interval between two pulses then reads 0, 16.7 or 33.3 ms and says nothing
about the tempo. For either, :class:`MidiClockFollower`
fits a line to pulse index against arrival time over the last ``window_beats`` beats of
pulses (least squares from running sums: O(1) per pulse), so the frame quantisation averages
out over up to 96 pulses. Stamping alone moves a pulse by less than a frame. A pulse more than
two frames off the line (a stalled loop or sender) is clipped to two frames; when the newest
``min_pulses`` sit more than a frame off the older pulses' line, by their mean and their
median, the tempo has changed and the line restarts from them. The slope gives the tempo,
the line the beat position between pulses, and the slope's standard error the tempo's
spread. Measured errors: docs/live.md, "Following the DJ's tempo (MIDI clock)".
"""
from __future__ import annotations

from collections import deque

from kagura.runner.errors import InputError

__all__ = ["MidiClockFollower", "PPQ", "CLOCK_TYPES"]

#: MIDI clock pulses per quarter note (MIDI 1.0)
PPQ = 24
#: the message types a follower reads (others are ignored)
CLOCK_TYPES = frozenset(("clock", "start", "continue", "stop", "songpos"))


class MidiClockFollower:
    """Tempo and beat position of a MIDI clock from its messages and their arrival times.

    Parameters
    ----------
    window_beats : float
        Beats of pulses the tempo is fitted over (at most). Longer is steadier; a small tempo
        change (under about 2 %) is followed within one window.
    min_pulses : int
        Pulses needed before there is an estimate (12 = half a beat); also the number of
        newest pulses the tempo-change test looks at.
    gap_s : float
        A silence longer than this between two pulses (the sender paused, or was
        replaced) restarts the fit, so old pulses do not bend the new line.
    change_s : float
        The newest ``min_pulses`` this far (seconds) from the older pulses' line, by mean and
        median, are a tempo change; a pulse twice this far off is clipped. Frame stamping
        moves a pulse by less than one frame period, a tempo change moves them further with
        every pulse: one frame period (the node sets it from the loop's rate) never fired on
        stamping alone in the tests, and a 5 % change fires 1.5-2 beats after it.

    Attributes
    ----------
    running : bool
        True between ``start``/``continue`` and ``stop``: the beat position advances.
    position : int
        Song position in pulses of the next clock pulse (``songpos * 6`` after a song
        position, 0 after a start).
    pulses : int
        Clock pulses seen in all (running or not: most DJ software sends clock while stopped,
        and the tempo is followed then too).
    changes, clipped : int
        Tempo changes detected (line restarts), and pulses clipped to two frames off the line.

    Notes
    -----
    The DJ software's tempo and beat of seed section 5.3 (there: Ableton Link). Feed ``t`` as
    the best guess of the arrival time: the node passes the source's arrival stamp, or for a
    source without one the middle of the two polls that bracket it, on the wall clock, not
    the frame that polled it.
    """

    def __init__(self, window_beats: float = 4.0, min_pulses: int = 12, gap_s: float = 0.5,
                 change_s: float = 1 / 60):
        if not window_beats > 0:
            raise InputError(f"MIDI clock: window_beats must be positive, got {window_beats}")
        self.window = max(int(round(window_beats * PPQ)), 3)
        self.min_pulses = max(int(min_pulses), 3)
        self.gap_s = float(gap_s)
        self.change_s = float(change_s)
        self.changes = 0
        self.clipped = 0
        self.running = False
        self.position = 0
        self.pulses = 0
        self._offset = None     # song position (pulses) minus pulse counter while running
        self._last = None       # stamp of the last pulse
        self._fit = None        # (stamp at pulse c0, seconds per pulse, c0, spread in BPM)
        self._restart([])

    # ---------------------------------------------------------------- input
    def feed(self, t: float, msg) -> None:
        """Read one message that arrived at ``t`` seconds (loop time); non-clock messages are ignored.

        Parameters
        ----------
        t : float
        msg : mido.Message
        """
        kind = getattr(msg, "type", None)
        if kind == "clock":
            t = float(t)
            if self._last is not None and t - self._last > self.gap_s:
                self._restart([])
            self._last = t
            self._pulse(self.pulses, t)
            if self.running:
                if self._offset is None:  # the first clock after start/continue: it is `position`
                    self._offset = self.position - self.pulses
                self.position = self.pulses + self._offset + 1
            self.pulses += 1
        elif kind == "start":
            self.running, self.position, self._offset = True, 0, None
        elif kind == "continue":
            self.running, self._offset = True, None
        elif kind == "stop":
            self.running, self._offset = False, None
        elif kind == "songpos":
            self.position, self._offset = int(msg.pos) * (PPQ // 4), None

    # ---------------------------------------------------------------- the line, O(1) per pulse
    # Running sums (n, x, y, xx, xy, yy) over the window's pulses and over its newest
    # min_pulses, relative to a base pulse so that an hour-long set (170,000 pulses) never
    # cancels digits. The window's line gives the tempo and the beat; the line of the older
    # pulses (the difference of the two sums) is what the newest are tested against.
    def _restart(self, points) -> None:
        """Start the line again from ``points`` [(counter, stamp)] (a gap, a tempo change, a rebase)."""
        self._base = points[0] if points else None
        self._pts = deque(maxlen=self.window)
        self._rec = deque(maxlen=self.min_pulses)
        self._sa = [0, 0.0, 0.0, 0.0, 0.0, 0.0]
        self._sr = [0, 0.0, 0.0, 0.0, 0.0, 0.0]
        for c, t in points:
            self._push(c, t)
        self._dirty = True

    def _sums(self, sums, c, t, sign) -> None:
        x, y = c - self._base[0], t - self._base[1]
        sums[0] += sign
        sums[1] += sign * x
        sums[2] += sign * y
        sums[3] += sign * x * x
        sums[4] += sign * x * y
        sums[5] += sign * y * y

    def _push(self, c, t) -> None:
        for q, sums in ((self._pts, self._sa), (self._rec, self._sr)):
            if len(q) == q.maxlen:
                self._sums(sums, *q[0], -1)
            q.append((c, t))
            self._sums(sums, c, t, 1)

    @staticmethod
    def _line(s):
        """(seconds per pulse, stamp at the base pulse, rms residual, centred sum xx), or None."""
        n = s[0]
        if n < 3:
            return None
        sxx = s[3] - s[1] * s[1] / n
        sxy = s[4] - s[1] * s[2] / n
        syy = s[5] - s[2] * s[2] / n
        if not (sxx > 0 and sxy > 0):
            return None
        slope = sxy / sxx
        rms = (max(syy - slope * sxy, 0.0) / max(n - 2, 1)) ** 0.5
        return slope, (s[2] - slope * s[1]) / n, rms, sxx

    def _refit(self) -> None:
        self._dirty = False
        self._fit = None
        line = self._line(self._sa) if self._sa[0] >= self.min_pulses else None
        if line is None:
            return
        slope, icpt, rms, sxx = line
        bpm = 60.0 / (slope * PPQ)
        spread = bpm * rms / sxx ** 0.5 / slope             # standard error of the slope, in BPM
        self._fit = (self._base[1] + icpt, slope, self._base[0], spread)

    def _get(self):
        if self._dirty:
            self._refit()
        return self._fit

    def _pulse(self, c: int, t: float) -> None:
        """One clock pulse: kept, then the newest pulses tested against the older ones' line."""
        if self._base is None:
            self._base = (c, t)
        elif c - self._base[0] > 8 * self.window:   # rebase: O(window), once every 8 windows
            self._restart(list(self._pts))
        k = self.min_pulses
        if self._sa[0] >= 2 * k:
            # a pulse more than two frames off the line (a frame the loop ran very late, a
            # hiccup of the sender) is clipped to two frames: stamping alone never moves one
            # that far, and one stamp must not bend a line of 96. A tempo change moves the
            # newest pulses past one frame (the test below) before any reaches two
            line = self._line(self._sa)
            if line is not None:
                pred = self._base[1] + line[1] + line[0] * (c - self._base[0])
                lim = 2.0 * self.change_s
                if abs(t - pred) > lim:
                    self.clipped += 1
                    t = pred + (lim if t > pred else -lim)
        self._push(c, t)
        self._dirty = True
        if self._sa[0] < 3 * k:
            return
        old = self._line([a - b for a, b in zip(self._sa, self._sr)])
        if old is None:
            return
        slope, icpt, rms, _ = old
        sr = self._sr
        # mean distance of the newest k pulses from the older pulses' line, from the sums
        lim = max(self.change_s, 3.5 * rms / k ** 0.5)
        drift = abs(sr[2] - icpt * sr[0] - slope * sr[1]) / sr[0]
        if drift > lim:
            # confirmed by the median: a burst (a stalled loop or sender, a few pulses stamped
            # together) moves the mean, a tempo change moves them all
            bc, bt = self._base
            r = sorted(ti - bt - icpt - slope * (ci - bc) for ci, ti in self._rec)
            if min(abs(r[(k - 1) // 2]), abs(r[k // 2])) > lim:
                self.changes += 1
                self._restart(list(self._rec))

    # ---------------------------------------------------------------- estimates
    @property
    def bpm(self) -> float | None:
        """Tempo in beats per minute, or None before ``min_pulses`` pulses."""
        f = self._get()
        return None if f is None else 60.0 / (f[1] * PPQ)

    @property
    def spread_bpm(self) -> float | None:
        """Standard error of :attr:`bpm` (BPM) from the line's residuals, or None."""
        f = self._get()
        return None if f is None else float(f[3])

    def beat(self, t: float) -> float | None:
        """Song position in beats (quarter notes) at time ``t``, from the fitted line.

        Returns None while stopped, before the first clock after a start/continue, or
        before there is a tempo estimate.
        """
        f = self._get()
        if not self.running or self._offset is None or f is None:
            return None
        return (f[2] + (float(t) - f[0]) / f[1] + self._offset) / PPQ

    def __repr__(self):
        bpm = self.bpm
        return (f"MidiClockFollower({'running' if self.running else 'stopped'}, {self.pulses} pulses, "
                f"{'no tempo yet' if bpm is None else f'{bpm:.2f} BPM'})")
