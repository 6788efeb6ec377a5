"""The type stubs (python/harness/_harness.pyi) cover the compiled module's
public names and members, and the docstrings render in help()."""

import ast
import pathlib
import pydoc

import harness
from harness import _harness

STUB = pathlib.Path(harness.__file__).with_name("_harness.pyi")


def stub_names():
    tree = ast.parse(STUB.read_text())
    top, members = set(), {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            top.add(node.name)
            members[node.name] = {n.name for n in node.body if isinstance(n, ast.FunctionDef)}
        elif isinstance(node, ast.FunctionDef):
            top.add(node.name)
        elif isinstance(node, ast.AnnAssign):
            top.add(node.target.id)
    return top, members


def test_every_public_name_and_member_has_a_stub():
    top, members = stub_names()
    public = {n for n in dir(_harness) if not n.startswith("_")}
    assert public <= top, public - top
    for cls in ("VecEnv", "Scene"):
        real = {n for n in dir(getattr(_harness, cls)) if not n.startswith("__")}
        assert real <= members[cls], (cls, real - members[cls])
    assert (STUB.parent / "py.typed").exists()


def test_help_renders_the_docstrings():
    text = pydoc.render_doc(harness.VecEnv, renderer=pydoc.plaintext)
    assert "autoreset_mode" in text and "action_repeat" in text and "final_obs" in text
    assert "check_env" in pydoc.render_doc(harness.Env, renderer=pydoc.plaintext)
    assert "observation_space" in pydoc.render_doc(harness, renderer=pydoc.plaintext)
    assert "render" in pydoc.render_doc(_harness.VecEnv, renderer=pydoc.plaintext)
