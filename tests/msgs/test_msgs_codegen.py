"""The committed generated code matches the .proto, and the check notices when it does not."""

from __future__ import annotations

import ast
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from horizon_nav.msgs import codegen

PROJECT = Path(__file__).resolve().parents[2]
PROTO = PROJECT / "device" / "proto"
MSGS = PROJECT / "device" / "horizon_nav" / "msgs"


def run_codegen(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "horizon_nav.msgs.codegen", *args],
                          capture_output=True, text=True, check=False)  # fmt: skip


def test_check_passes_on_the_committed_code() -> None:
    out = run_codegen("--check")
    assert out.returncode == 0, out.stderr
    assert "up to date" in out.stdout


@pytest.fixture
def temp_copy(tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the proto tree and of the committed generated files."""
    proto = tmp_path / "proto"
    shutil.copytree(PROTO, proto)
    out = tmp_path / "msgs"
    for rel in codegen.committed(MSGS):
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(MSGS / rel, out / rel)
    return proto, out


def test_check_fails_with_a_diff_when_a_proto_field_changes(temp_copy: tuple[Path, Path]) -> None:
    proto, out = temp_copy
    path = proto / "horizon_nav" / "v1" / "messages.proto"
    text = path.read_text()
    assert text.count("optional double height_m = 8;") == 2  # Fix and Track
    path.write_text(text.replace("optional double height_m = 8;",
                                 "optional double altitude_m = 8;", 1))  # fmt: skip
    args = ("--proto-root", str(proto), "--out-dir", str(out))
    bad = run_codegen("--check", *args)
    assert bad.returncode == 1
    assert "does not match" in bad.stderr
    assert "differs: v1/messages_pb2.py" in bad.stderr
    assert "differs: v1/messages_pb2.pyi" in bad.stderr
    assert "altitude_m" in bad.stderr  # the diff shows the change
    assert "make proto" in bad.stderr
    # Regenerating fixes it.
    assert run_codegen(*args).returncode == 0
    assert run_codegen("--check", *args).returncode == 0
    assert "altitude_m" in (out / "v1" / "messages_pb2.pyi").read_text()


def test_check_reports_missing_stale_and_edited_files(temp_copy: tuple[Path, Path]) -> None:
    proto, out = temp_copy
    (out / "v1" / "messages_pb2.pyi").unlink()
    (out / "v1" / "old_pb2.py").write_text("# stale\n")
    init = out / "v1" / "__init__.py"
    init.write_text(init.read_text() + "x = 1\n")
    bad = run_codegen("--check", "--proto-root", str(proto), "--out-dir", str(out))
    assert bad.returncode == 1
    assert "missing: v1/messages_pb2.pyi" in bad.stderr
    assert "stale (no .proto generates it): v1/old_pb2.py" in bad.stderr
    assert "differs: v1/__init__.py" in bad.stderr
    codegen.write(codegen.generate(proto), out)
    assert not (out / "v1" / "old_pb2.py").exists()
    assert codegen.drift(codegen.generate(proto), codegen.committed(out)) == []


def test_a_broken_proto_is_a_clear_error(temp_copy: tuple[Path, Path]) -> None:
    proto, out = temp_copy
    path = proto / "horizon_nav" / "v1" / "messages.proto"
    path.write_text(path.read_text().replace("uint64 seq = 2;", "uint64 seq = 1;"))
    bad = run_codegen("--check", "--proto-root", str(proto), "--out-dir", str(out))
    assert bad.returncode == 2
    assert "protoc failed" in bad.stderr
    assert "already been used" in bad.stderr


def test_generated_module_imports_only_the_protobuf_runtime() -> None:
    code = (
        "import sys\n"
        "from horizon_nav.msgs.v1 import messages_pb2 as pb\n"
        "assert pb.Fix.DESCRIPTOR.full_name == 'horizon_nav.v1.Fix'\n"
        "mods = [m for m in sys.modules if m.startswith('horizon_nav')]\n"
        "print(','.join(sorted(mods)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert out.stdout.strip().split(",") == [
        "horizon_nav", "horizon_nav.msgs", "horizon_nav.msgs.errors", "horizon_nav.msgs.v1",
        "horizon_nav.msgs.v1.messages_pb2",
    ]  # fmt: skip
    text = (MSGS / "v1" / "messages_pb2.py").read_text()
    imports = {line for line in text.splitlines() if line.startswith(("import ", "from "))}
    assert all(line.startswith("from google.protobuf") for line in imports), imports


def test_generated_classes_live_where_they_are_imported_from() -> None:
    from horizon_nav.msgs.v1 import messages_pb2 as pb

    fix = pb.Fix(ok=True, lat_deg=1.5)
    assert type(fix).__module__ == "horizon_nav.msgs.v1.messages_pb2"
    assert pickle.loads(pickle.dumps(fix)) == fix
    assert pb.DESCRIPTOR.name == "horizon_nav/v1/messages.proto"  # the real proto path


def test_core_never_imports_msgs() -> None:
    """The dependency points one way: msgs may import core types, core never imports msgs."""
    core = PROJECT / "device" / "horizon_nav" / "core"
    offenders = []
    for path in core.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            if any(n == "horizon_nav.msgs" or n.startswith("horizon_nav.msgs.") for n in names):
                offenders.append(f"{path.relative_to(PROJECT)}:{node.lineno}")
    assert offenders == []
