from modeground.cli import app

app(prog_name="modeground")
