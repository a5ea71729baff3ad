"""The legend of ``companion fly``'s measurement lines, printed by ``fly --help`` and quoted in
docs/localization.md ("Reading the console"); no imports, so ``--help`` stays fast."""

LEGEND = """\
reading a measurement line:
  wp 12/121        the waypoint measured (continuous sampling: bin 394 to wp 12/121, the
                   bin's number and the waypoint flown towards)
  1234 m           horizontal distance flown so far
  RSSI -61.2 dBm   the reading (a bin: the dB mean of its readings)
  ML-CH/DRL (x, y) the primary estimate, east and north of the origin in metres; "no fix yet"
                   before the first
  err 12.3 m       the true error: only with a simulated radio, which knows the emitter
  r95 25.0 m       the 95 % radius the estimator states: the emitter is inside that circle
                   about the estimate with probability 0.95 ("fit": ML-CH's own covariance;
                   otherwise the posterior of every reading)
  crlb 4.1 m       the Cramer-Rao bound of the fix's anchors: a floor, never an error bar
  r95 not bounded  the readings do not close the 95 % region inside the survey's domain
                   (the survey grown by half its longer side, at least 200 m), so no radius:
                   "outside the survey ..., towards N" (the emitter at or beyond that edge),
                   "unbounded: ... towards N; fly that way" or "implausible: far beyond the
                   survey" (no fix)
the table after the flight, column state: "fix" (a fix of the newest anchors), "held" (no
fix of them: the last fix kept), "implausible" (an estimate far beyond the survey), "no fix".
the last block is the result: the estimate in WGS84 and MGRS, its 95 % radius, and "held
below 20 m since 1,020 m" once the error (true, else the 95 % radius) stays under theta."""
