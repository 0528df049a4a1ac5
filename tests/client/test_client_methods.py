"""Every client method against a real ``artgrid serve``, once with the sync client and once with the async one."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from client import Conflict, InvalidInput, NotFound, Unauthorized
from schemas import CategoryTree, ObjectPose

TOWER = [("beam", 100, 120, 0), ("cube", 100, 100, 0), ("cube", 100, 80, 0)]
ROW = [("cylinder", 60, 100, 0), ("cylinder", 100, 100, 0), ("cylinder", 140, 100, 0)]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
BEAM, CUBE, CYLINDER = 101, 100, 102


def test_learn_then_recognize(any_client: Any, cell: str) -> None:
    first = any_client.learn(TOWER, cell=cell, sequence=[0, 1, 2])
    assert first.cell == cell and first.mode == "learn"
    assert first.cell_created and first.ga1.created and first.ga2.created
    assert not first.recognized
    assert first.observation_id is not None
    assert [s.type for s in first.assembly_sequence] == [BEAM, CUBE, CUBE]

    # The same scene as dicts and as models: it resonates with the categories it created.
    again = any_client.learn(
        [{"type": "beam", "x": 100, "y": 120}, ObjectPose(type="cube", x=100, y=100), ("cube", 100, 80)], cell=cell
    )
    assert not again.ga1.created and not again.ga2.created
    assert (again.ga1.category, again.ga2.category) == (first.ga1.category, first.ga2.category)
    assert again.observation_id is not None and again.observation_id != first.observation_id

    seen = any_client.recognize(TOWER, cell=cell)
    assert seen.mode == "recognize" and seen.recognized and seen.observation_id is None
    assert (seen.ga1.category, seen.ga2.category) == (first.ga1.category, first.ga2.category)
    # Two learning events; the recognition changed nothing.
    assert any_client.cell(cell).observations == 2


def test_observe_with_explicit_mode(any_client: Any, cell: str) -> None:
    any_client.observe(ROW, cell=cell)
    reply = any_client.observe(ROW, cell=cell, mode="recognize")
    assert reply.mode == "recognize" and reply.recognized
    assert any_client.cell(cell).observations == 1


def test_observe_an_image_bytes_and_path(
    any_client: Any, cell: str, render_png: Callable[..., bytes], tmp_path: Path
) -> None:
    data = render_png(TOWER)
    reply = any_client.learn(image=data, cell=cell)
    assert sorted(o.type for o in reply.objects) == [CUBE, CUBE, BEAM]
    path = tmp_path / "tower.png"
    path.write_bytes(render_png(TOWER, seed=3))
    seen = any_client.recognize(image=path, cell=cell)
    assert sorted(o.type for o in seen.objects) == [CUBE, CUBE, BEAM]
    assert seen.ga1.category == reply.ga1.category


def test_demonstrate_object_lists(any_client: Any, cell: str) -> None:
    frames = [TOWER[:1], TOWER[:2], TOWER]
    reply = any_client.demonstrate(frames, cell=cell)
    assert [s.type for s in reply.assembly_sequence] == [BEAM, CUBE, CUBE]
    # The sequence follows the order of appearance: the beam first, then the lower cube, then the upper.
    assert [s.y_obs for s in reply.assembly_sequence] == pytest.approx([120, 100, 80], abs=1.0)
    assert any_client.cell(cell).observations == 1


def test_demonstrate_images_and_mixed_frames(any_client: Any, cell: str, render_png: Callable[..., bytes]) -> None:
    images = [render_png(TOWER[:n], seed=n) for n in (1, 2, 3)]
    reply = any_client.demonstrate(images, cell=cell)  # images only: multipart
    assert [s.type for s in reply.assembly_sequence] == [BEAM, CUBE, CUBE]
    mixed = any_client.demonstrate([TOWER[:1], images[1], TOWER], cell=cell, mode="recognize")  # JSON + base64
    assert mixed.mode == "recognize" and mixed.recognized
    assert mixed.ga2.category == reply.ga2.category


def test_cells_create_reset_delete(any_client: Any, cell: str) -> None:
    info = any_client.create_cell(cell, {"ga1": {"vigilance": 0.7}})
    assert (info.name, info.ga1_categories, info.observations) == (cell, 0, 0)
    assert info.config["ga1"]["vigilance"] == pytest.approx(0.7)
    with pytest.raises(Conflict) as conflict:
        any_client.create_cell(cell)
    assert conflict.value.status == 409 and conflict.value.error == "cell_exists"

    any_client.learn(TOWER, cell=cell)
    assert cell in {c.name for c in any_client.cells()}
    reset = any_client.reset_cell(cell)
    assert (reset.ga1_categories, reset.ga2_categories, reset.observations) == (0, 0, 0)
    assert reset.config["ga1"]["vigilance"] == pytest.approx(0.7)

    assert any_client.delete_cell(cell) is None
    assert cell not in {c.name for c in any_client.cells()}
    with pytest.raises(NotFound):
        any_client.cell(cell)


def test_categories_category_and_prototype(any_client: Any, cell: str) -> None:
    any_client.learn(TOWER, cell=cell, sequence=[2, 1, 0])
    any_client.learn(ROW, cell=cell)
    tree = any_client.categories(cell)
    assert isinstance(tree, CategoryTree)
    assert (tree.ga1_count, tree.ga2_count) == (2, 2)
    ga1 = tree.tree[0].category
    ga2 = tree.tree[0].children[0]
    assert ga1.level == 1 and ga2.level == 2 and ga2.parent == ga1.id
    one = any_client.category(cell, ga2.id)
    assert one.id == ga2.id and one.level == 2
    assert [s.type for s in one.assembly_sequence] == [CUBE, CUBE, BEAM]
    png = any_client.prototype_png(cell, ga1.id)
    assert png.startswith(PNG_MAGIC) and len(png) > 100


def test_export_and_import(any_client: Any, cell: str, tmp_path: Path) -> None:
    any_client.learn(TOWER, cell=cell)
    any_client.learn(ROW, cell=cell)
    snapshot = any_client.export_cell(cell)
    assert isinstance(snapshot, bytes) and len(snapshot) > 0

    copy = f"{cell}-copy"
    info = any_client.import_cell(copy, snapshot)
    original = any_client.cell(cell)
    assert (info.ga1_categories, info.ga2_categories) == (original.ga1_categories, original.ga2_categories)
    assert any_client.recognize(ROW, cell=copy).recognized

    with pytest.raises(Conflict):
        any_client.import_cell(copy, snapshot)
    any_client.reset_cell(copy)
    path = tmp_path / "snapshot.npz"
    path.write_bytes(snapshot)
    replaced = any_client.import_cell(copy, path, replace=True)
    assert replaced.ga2_categories == original.ga2_categories
    any_client.delete_cell(copy)


def test_health(any_client: Any) -> None:
    assert any_client.health()["status"] == "ok"


# -- errors carry the service's code and message ----------------------------------------------------------------


def test_unknown_cell_and_category_are_not_found(any_client: Any, cell: str) -> None:
    with pytest.raises(NotFound) as missing:
        any_client.categories(f"{cell}-missing")
    assert missing.value.status == 404 and missing.value.error == "cell_not_found"
    assert f"{cell}-missing" in missing.value.message

    any_client.learn(TOWER, cell=cell)
    with pytest.raises(NotFound) as no_category:
        any_client.category(cell, 9999)
    assert no_category.value.error == "category_not_found"
    with pytest.raises(NotFound):
        any_client.prototype_png(cell, 9999)


def test_bad_input_found_by_the_service(any_client: Any, cell: str) -> None:
    with pytest.raises(InvalidInput) as unknown_type:
        any_client.learn([("sphere", 100, 100)], cell=cell)
    assert unknown_type.value.status == 422 and "sphere" in unknown_type.value.message
    with pytest.raises(InvalidInput) as broken:
        any_client.learn(image=PNG_MAGIC + b"not really a png", cell=cell)
    assert broken.value.status == 422
    with pytest.raises(InvalidInput):
        any_client.import_cell(cell, b"this is not a snapshot", replace=True)


@pytest.mark.parametrize("token", ["", "wrong-token"])
def test_changing_memory_needs_the_token(server: Any, cell: str, token: str) -> None:
    from client import ARTgridClient

    with ARTgridClient(server.url, token=token, retries=0) as anonymous:
        with pytest.raises(Unauthorized) as denied:
            anonymous.learn(TOWER, cell=cell)
        assert denied.value.status == 401 and denied.value.error == "unauthorized"
        assert denied.value.message  # the service's sentence, not just a status
        with pytest.raises(Unauthorized):
            anonymous.create_cell(cell)
        # Reads and recognition stay open (the server does not protect reads).
        assert cell not in {c.name for c in anonymous.cells()}
