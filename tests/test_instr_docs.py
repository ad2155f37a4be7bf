"""docs/scan.md carries the state table rendered from the code: they must not drift apart."""
from digibot import paths
from instrument.scanner import transitions_markdown


def test_scan_doc_has_the_current_transition_table():
    doc = (paths.ROOT / "docs" / "scan.md").read_text()
    block = doc.split("<!-- transitions:begin -->")[1].split("<!-- transitions:end -->")[0].strip()
    assert block == transitions_markdown()


def test_protocol_doc_has_the_current_command_and_error_tables():
    from digibot.protocol.docs import block, commands_markdown, errors_markdown

    doc = (paths.ROOT / "docs" / "protocol.md").read_text()
    assert block(doc, "commands") == commands_markdown()
    assert block(doc, "errors") == errors_markdown()


def test_every_command_of_the_table_is_served_by_the_simulator_and_parsed_by_the_driver():
    from digibot.protocol.commands import COMMANDS
    from sim.device import SimDevice

    handlers = {h for h in COMMANDS if hasattr(SimDevice, "_c_" + h.replace("*", "star_").replace(":", "_")
                                               .replace("?", "_q").lower())}
    assert handlers == set(COMMANDS)
    assert all(callable(c.parse) for c in COMMANDS.values())


def test_scan_doc_has_the_current_pose_table():
    from digibot.poses import poses_markdown

    doc = (paths.ROOT / "docs" / "scan.md").read_text()
    block = doc.split("<!-- poses:begin -->")[1].split("<!-- poses:end -->")[0].strip()
    assert block == poses_markdown()
