"""docs/participant-api.md against /openapi.json: every example marked ``<!-- shape: Name -->``
has exactly the fields of the model ``Name`` (nested objects too), the query table lists exactly
each query kind's fields, and every model of the participant API's responses is described."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from app.web.schemas import QUERY_SHAPES

DOC = Path(__file__).resolve().parents[2] / "docs" / "participant-api.md"
EXAMPLE = re.compile(r"<!-- shape: (\w+) -->\n```json\n(.*?)\n```", re.S)
QUERY_TABLE = re.compile(r"<!-- shape-table: queries -->\n((?:\|.*\|\n)+)")
PARTICIPANT_ROUTES = (
    "/api/sessions/{token}",
    "/api/sessions/{token}/answers",
    *(f"/api/sessions/{{token}}/{page}" for page in ("protocol", "consent", "pages", "practice", "questionnaire")),
)


@pytest.fixture(scope="module")
def doc() -> str:
    return DOC.read_text(encoding="utf-8")


@pytest.fixture
def schemas(client) -> dict[str, Any]:
    return client.get("/openapi.json").json()["components"]["schemas"]


def ref_name(schema: dict[str, Any]) -> str | None:
    return schema["$ref"].rsplit("/", 1)[-1] if "$ref" in schema else None


def model_of(schema: dict[str, Any], example: Any) -> str | None:
    """The model an example value stands for: a ``$ref``, the non-null one of ``X | None``, the
    one of a discriminated union its ``kind`` selects."""
    if "$ref" in schema:
        return ref_name(schema)
    if "discriminator" in schema and isinstance(example, dict):
        return schema["discriminator"]["mapping"][example["kind"]].rsplit("/", 1)[-1]
    for option in schema.get("anyOf", []):
        if option.get("type") != "null":
            return model_of(option, example)
    return None


def is_placeholder(value: Any) -> bool:
    return isinstance(value, dict) and "..." in value


def check_example(example: dict[str, Any], name: str, schemas: dict[str, Any], seen: set[str], where: str) -> None:
    seen.add(name)
    properties = schemas[name]["properties"]
    only_doc, only_schema = set(example) - set(properties), set(properties) - set(example)
    assert not only_doc and not only_schema, (
        f"{where} ({name}): only in the doc {only_doc}, only in the schema {only_schema}"
    )
    for key, value in example.items():
        if isinstance(value, list) and value and isinstance(value[0], dict):
            value, schema = value[0], properties[key].get("items", {})
        else:
            schema = properties[key]
        if isinstance(value, dict) and not is_placeholder(value):
            nested = model_of(schema, value)
            assert nested is not None, f"{where}.{key}: the schema has no model here"
            check_example(value, nested, schemas, seen, f"{where}.{key}")


def models_reachable(name: str, schemas: dict[str, Any], found: set[str]) -> set[str]:
    if name not in found:
        found.add(name)
        for ref in re.findall(r'"#/components/schemas/(\w+)"', json.dumps(schemas[name])):
            models_reachable(ref, schemas, found)
    return found


def documented(doc: str, schemas: dict[str, Any]) -> set[str]:
    seen: set[str] = set()
    for name, text in EXAMPLE.findall(doc):
        assert name in schemas, f"the doc shows a model {name!r} the schema does not have"
        check_example(json.loads(text), name, schemas, seen, name)
    return seen


def test_every_example_has_exactly_its_models_fields(doc, schemas):
    assert len(EXAMPLE.findall(doc)) >= 5
    documented(doc, schemas)


def test_the_query_table_lists_each_kinds_fields(doc, schemas):
    rows = [line.split("|")[1:-1] for line in QUERY_TABLE.search(doc).group(1).splitlines()[2:]]
    listed = {kind.strip().strip("`"): set(re.findall(r"`(\w+)`", fields)) for kind, fields, *_ in rows}
    assert set(listed) == set(QUERY_SHAPES)
    for kind, fields in listed.items():
        name = QUERY_SHAPES[kind].__name__
        assert fields | {"seq", "kind"} == set(schemas[name]["properties"]), kind


def test_every_model_of_the_participant_responses_is_in_the_doc(doc, schemas, client):
    spec = client.get("/openapi.json").json()
    used: set[str] = set()
    for path in PARTICIPANT_ROUTES:
        for operation in spec["paths"][path].values():
            for response in operation["responses"].values():
                name = ref_name(response["content"]["application/json"]["schema"])
                if name != "HTTPValidationError":  # FastAPI's own; the app answers ErrorBody instead
                    models_reachable(name, schemas, used)
            body = operation.get("requestBody")
            if body:
                models_reachable(ref_name(body["content"]["application/json"]["schema"]), schemas, used)
    described = documented(doc, schemas) | {shape.__name__ for shape in QUERY_SHAPES.values()}
    models = {name for name in used if "properties" in schemas[name]}
    assert models - described == set(), "models of the participant API that docs/participant-api.md leaves out"
    for name in used - models:  # the enums (algorithm, origin): every value is named in the doc
        assert all(f"{value}" in doc for value in schemas[name]["enum"]), name
