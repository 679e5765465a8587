"""What several test modules share: plates, closed loops by hand, outside FMUs, fmpy's command
line, the plain C hosts, patches of the FMUs' slaves, the tables a run prints, and an
independent reference solver. Tests import these, never each other."""
