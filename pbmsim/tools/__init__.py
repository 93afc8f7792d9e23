"""What users do with scenes and logs besides running them: replay and verify a log, diff two
logs, check golden logs, sweep parameters, plot, and bench solvers (speed against error).

Tools use the run pipeline and the log package; nothing below them imports a tool."""
