"""Bring a shipped policy folder written by an earlier version up to date, without its training run.

    python scripts/upgrade_policy.py policies/quiet --report docs/results/report.json

``policy.json`` is rewritten in today's format (``qw_warp.policy.folder.POLICY_FORMAT``) from the env config
it holds: the deployment fields and the ``simulation`` section a runner needs are derived from that config
exactly as an export would derive them, while ``onnx`` and ``training`` are kept. ``policy.onnx`` is
not touched. With ``--report``, ``MODEL_CARD.md`` is refreshed: its description (from the policy's own
env config) and ``## Use`` (the K to feed, the nominal command) are rewritten, its evaluation and
targets are replaced by the report's figures for the policy's variant, as ``scripts/ship_policy.py``
writes them, and every other section is kept (so is the targets section of a report without targets
for the variant: no section is ever lost). A report that holds no evaluation of the policy's variant
is refused. The folder is checked as any script checks one (``qw_warp.policy.folder``, here in the form
that accepts an earlier format), and the upgraded ``policy.json`` is checked whole, against the model
too, before anything is written; both files are written atomically.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Annotated, Any

import tyro

from qw_warp.checks import read_json_object
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.files import write_atomically, write_json
from qw_warp.policy.folder import check_policy_folder

CARD = "MODEL_CARD.md"


@dataclasses.dataclass(frozen=True)
class UpgradeArgs:
    folder: tyro.conf.Positional[Annotated[pathlib.Path, tyro.conf.arg(metavar="POLICY")]]
    """Policy folder (policy.onnx + policy.json, and MODEL_CARD.md with --report)."""
    report: pathlib.Path | None = None
    """report.json of scripts/evaluate.py whose figures replace the card's evaluation."""


def upgraded_metadata(metadata: dict[str, Any]) -> dict[str, Any]:
    """``metadata`` in today's format: every field derived from its ``env_config`` regenerated."""
    from configs.env import EnvConfig
    from configs.serialize import from_dict
    from qw_warp.policy.folder import POLICY_FORMAT
    from qw_warp.sim.metadata import deployment_metadata
    from qw_warp.sim.model import build_model

    config = from_dict(EnvConfig, metadata["env_config"], where="policy.json env_config")
    derived = deployment_metadata(config, *build_model(config))
    return {"format": POLICY_FORMAT, "onnx": metadata["onnx"], "training": metadata["training"], **derived}


def recorded_recipe(metadata: dict[str, Any]) -> str:
    """What the policy's own env config says of Eq. 12 and K (the config of its training)."""
    penalty, gait = metadata["env_config"]["noise_penalty"], metadata["env_config"]["gait"]
    scale = metadata["env_config"]["rewards"]["noise_penalty"]
    k = "K ~ U[0, 1] per episode" if penalty["k_mode"] == "uniform" else f"K fixed at {penalty['k_fixed']:g}"
    source = "sole corners" if penalty["velocity_source"] == "corners" else "foot centre of mass"
    parts = [
        f"Eq. 12 with scale {scale:g} on the {source}" if scale else "no Eq. 12 (scale 0)",
        k,
        "behind a K curriculum" if penalty["k_curriculum"] else "no K curriculum",
        f"gait-clock K relief {gait.get('k_relief', 0.0):g}",
    ]
    return "; ".join(parts)


def refreshed_card(card: str, metadata: dict[str, Any], sections: tuple[list[str], list[str]] | None) -> str:
    """``card`` with its description and ``## Use`` written from today's ``metadata`` and (with
    ``sections``, a report's evaluation and targets) its evaluation and targets replaced; every other
    section is kept as it is, and so is a section the report has nothing for: no section is lost."""
    from qw_warp.evaluation.cards import use_section

    variant = metadata["training"]["config"]
    title, *chunks = card.split("\n## ")
    new = {} if sections is None else {"Evaluation": sections[0], "Targets": sections[1]}
    lines = [
        title.splitlines()[0],
        "",
        f"Variant `{variant}`, as its training recorded it: {recorded_recipe(metadata)}. Trained before the "
        "controlled comparison of the variants (docs/RESULTS.md says what differs).",
        "",
        *use_section(metadata),
    ]
    placed = set()
    for chunk in chunks:
        heading = chunk.split("\n", 1)[0]
        replacement = next((key for key, text in new.items() if heading.startswith(key) and text), None)
        if heading == "Use":
            continue  # written above
        if replacement is not None:
            lines += new[replacement]
            placed.add(replacement)
        else:
            lines += [f"## {chunk.rstrip()}", ""]
    for key, text in new.items():
        if key not in placed:
            lines += text
    return "\n".join(lines)


def main(args: UpgradeArgs) -> None:
    from qw_warp.evaluation.cards import report_sections
    from qw_warp.policy.folder import check_policy
    from qw_warp.sim.metadata import check_against_model

    metadata = check_policy_folder(args.folder, "POLICY", upgradable=True)
    sections = None
    if args.report is not None:
        report = read_json_object(args.report, "--report", "a report.json of scripts/evaluate.py", ["main"])
        if not (args.folder / CARD).is_file():
            raise ConfigError(f"POLICY {args.folder} has no {CARD} to refresh")
        sections = report_sections(report, metadata["training"]["config"], f"--report {args.report}")
    upgraded = upgraded_metadata(metadata)
    onnx_path = args.folder / "policy.onnx"
    check_policy(
        json.loads(json.dumps(upgraded, default=float)),
        onnx_path.read_bytes(),
        f"the upgraded {args.folder / 'policy.json'}",
        f"POLICY {onnx_path}",
        check_against_model,
    )
    card = None if sections is None else refreshed_card((args.folder / CARD).read_text(), upgraded, sections)
    write_json(args.folder / "policy.json", upgraded)
    if card is not None:
        write_atomically(args.folder / CARD, card.encode())
    print(
        f"{args.folder}: policy.json in format {upgraded['format']!r}"
        + (", model card refreshed" if card else "")
    )


if __name__ == "__main__":
    run(main, UpgradeArgs, description=__doc__)
