import typer
from typer.testing import CliRunner

from tadreamer import __version__
from tadreamer.cli import app
from tadreamer.cli.common import handle_errors
from tadreamer.errors import InputFileError

runner = CliRunner()


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"tadreamer {__version__}"


def test_help_lists_frames_and_stages():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "imagine" in result.output and "'start'" in result.output


def test_domain_error_is_one_line_without_traceback():
    demo = typer.Typer()

    @demo.command()
    @handle_errors
    def load(path: str) -> None:
        raise InputFileError(path, "not a readable PLY file [truncated]")

    @demo.command()
    def other() -> None:  # a second command keeps typer in sub-command mode
        """Unused."""

    result = runner.invoke(demo, ["load", "cloud.ply"])
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert lines == ["error: cloud.ply: not a readable PLY file [truncated]"]
    assert "Traceback" not in result.output
