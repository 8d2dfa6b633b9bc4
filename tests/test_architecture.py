"""The shape ARCHITECTURE.md promises: no import circles, no catch-all crate or file, and its
dependency table equal to the crates' Cargo.toml (scripts/check_architecture.py)."""

import importlib.util
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("check_architecture", ROOT / "scripts" / "check_architecture.py")
check = importlib.util.module_from_spec(spec)
spec.loader.exec_module(check)


def test_the_tree_keeps_the_architecture():
    assert check.findings() == []


def test_a_circle_through_super_is_found(tmp_path, monkeypatch):
    crate = tmp_path / "crates" / "demo" / "src"
    (crate / "shop").mkdir(parents=True)
    (tmp_path / "crates" / "demo" / "Cargo.toml").write_text('[package]\nname = "demo"\n')
    (crate / "lib.rs").write_text("pub mod shop;\n")
    (crate / "shop" / "mod.rs").write_text("mod till;\npub struct Price;\npub fn total() { till::ring(); }\n")
    (crate / "shop" / "till.rs").write_text("use super::Price;\npub fn ring() {}\n")
    monkeypatch.setattr(check, "ROOT", tmp_path)
    (tmp_path / "py" / "perception").mkdir(parents=True)
    circles = check.cycles(check.rust_edges())
    assert [sorted(f.name for f in c) for c in circles] == [["mod.rs", "till.rs"]]
    # Moving Price into its own file breaks the circle: the facade only declares and uses.
    (crate / "shop" / "mod.rs").write_text("mod price;\nmod till;\npub use price::Price;\npub fn total() { till::ring(); }\n")
    (crate / "shop" / "price.rs").write_text("pub struct Price;\n")
    (crate / "shop" / "till.rs").write_text("use super::price::Price;\npub fn ring() {}\n")
    assert check.cycles(check.rust_edges()) == []


def test_an_undocumented_dependency_is_found(tmp_path, monkeypatch):
    shutil.copytree(ROOT / "crates", tmp_path / "crates", ignore=shutil.ignore_patterns("target"))
    shutil.copy(ROOT / "ARCHITECTURE.md", tmp_path / "ARCHITECTURE.md")
    manifest = tmp_path / "crates" / "ec-control" / "Cargo.toml"
    manifest.write_text(manifest.read_text().replace("[dependencies]\n", '[dependencies]\nregex = "1"\n'))
    monkeypatch.setattr(check, "ROOT", tmp_path)
    found = check.findings()
    assert any("ec-control/Cargo.toml depends on regex" in f for f in found), found
