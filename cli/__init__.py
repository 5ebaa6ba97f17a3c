"""camp-cli: the project's command line (thin click wrappers over library functions)."""

# click ctx.meta key: how a command stopped mid-training resumes (printed by cli.main on a stop)
RESUME_HINT = "camp.resume_hint"
