#!/usr/bin/env python3
"""Convert a PyTorch checkpoint to the safetensors file the Rust crate loads.

    python weights_convert/convert.py INPUT.pth OUTPUT.safetensors [--f16] [--config JSON]

The layout is detected from the checkpoint itself:

  * reference MFOS checkpoint: a state_dict with this project's keys
    (SPEC 5.3), bare or under 'model' / 'state_dict', optionally with a
    'config' entry (dict or JSON string). Without one, the config is
    inferred from tensor shapes; the head counts and img_size cannot be
    inferred and must then be given with --config.
    Output metadata: "mfos_contents": "full".
  * CroCo v2 release checkpoint: {'model': state_dict, 'croco_kwargs': {...}}.
    Encoder and decoder keys map over unchanged; mask_token and
    prediction_head.* are dropped; the MFOS-only tensors (pose_*, head.*) are
    absent and listed in the "mfos_absent" metadata.
    Output metadata: "mfos_contents": "croco_init".

--config takes a JSON object (inline, or a path to a .json file) whose fields
override the checkpoint's / inferred config. --f16 stores float tensors as
float16. Metadata always has "format": "pt", "mfos_config" and
"mfos_format_version".
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mfos_ref as ref  # noqa: E402
import st_io  # noqa: E402

FORMAT_VERSION = "1"

# Keys a CroCo checkpoint may carry that MFOS does not use.
CROCO_DROPPED = re.compile(r"^(mask_token|prediction_head\..*)$")
# Prefixes shared by CroCo v2 and MFOS (same module names and shapes).
SHARED_PREFIXES = ("patch_embed.", "enc_blocks.", "enc_norm.", "decoder_embed.",
                   "dec_blocks.", "dec_norm.")
MFOS_ONLY_PREFIXES = ("pose_embed.", "pose_blocks.", "pose_norm.", "pose_dec_blocks.",
                      "pose_dec_norm.", "head.")


class ConversionError(Exception):
    pass


# --------------------------------------------------------------------------
# Loading and layout detection
# --------------------------------------------------------------------------

def load_checkpoint(path) -> object:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # e.g. argparse.Namespace stored next to the weights
        print(f"note: safe (weights_only) load failed ({type(err).__name__}); "
              f"retrying with weights_only=False - only do this for files you trust",
              file=sys.stderr)
        return torch.load(path, map_location="cpu", weights_only=False)


def _is_state_dict(obj) -> bool:
    return isinstance(obj, dict) and len(obj) > 0 and all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in obj.items())


def detect_layout(ckpt) -> Tuple[str, Dict[str, torch.Tensor], dict]:
    """-> (layout, state_dict, extra) with layout in {"mfos", "croco"}."""
    if not isinstance(ckpt, dict):
        raise ConversionError(f"unknown checkpoint layout: top level is a {type(ckpt).__name__}, "
                              "expected a dict (state_dict or {'model': ...})")
    if _is_state_dict(ckpt):
        sd, extra = ckpt, {}
    else:
        for key in ("model", "state_dict"):
            if key in ckpt and _is_state_dict(ckpt[key]):
                sd, extra = ckpt[key], {k: v for k, v in ckpt.items() if k != key}
                break
        else:
            raise ConversionError(
                "unknown checkpoint layout: no state_dict found (top-level keys: "
                f"{sorted(map(str, ckpt))[:10]}); expected a state_dict, {{'model': ...}} "
                "or {'state_dict': ...}")

    keys = set(sd)
    has_encoder = "patch_embed.proj.weight" in keys
    has_mfos = any(k.startswith(MFOS_ONLY_PREFIXES) for k in keys)
    if "croco_kwargs" in extra or (has_encoder and not has_mfos
                                   and any(CROCO_DROPPED.match(k) for k in keys)):
        return "croco", sd, extra
    if has_encoder and has_mfos:
        return "mfos", sd, extra
    sample = sorted(keys)[:8]
    raise ConversionError(
        "unknown checkpoint layout: neither an MFOS reference state_dict (needs "
        "patch_embed.*, pose_embed.*, head.*) nor a CroCo v2 checkpoint "
        f"({{'model', 'croco_kwargs'}}); first keys: {sample}")


# --------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------

def _depth(sd, prefix) -> int:
    idx = {int(m.group(1)) for k in sd if (m := re.match(re.escape(prefix) + r"(\d+)\.", k))}
    return max(idx) + 1 if idx else 0


def infer_from_shapes(sd) -> dict:
    """Every config field that tensor shapes determine."""
    cfg = {}
    if "patch_embed.proj.weight" in sd:
        w = sd["patch_embed.proj.weight"]
        cfg["enc_embed_dim"], cfg["patch_size"] = int(w.shape[0]), int(w.shape[-1])
    for field, prefix in (("enc_depth", "enc_blocks."), ("pose_depth", "pose_blocks."),
                          ("pose_dec_depth", "pose_dec_blocks."), ("dec_depth", "dec_blocks.")):
        if any(k.startswith(prefix) for k in sd):
            cfg[field] = _depth(sd, prefix)
    if "decoder_embed.weight" in sd:
        cfg["dec_embed_dim"] = int(sd["decoder_embed.weight"].shape[0])
    fc1 = "enc_blocks.0.mlp.fc1.weight"
    if fc1 in sd and "enc_embed_dim" in cfg:
        ratio = sd[fc1].shape[0] / cfg["enc_embed_dim"]
        cfg["mlp_ratio"] = int(ratio) if float(ratio).is_integer() else ratio
    cfg["objectness"] = "objectness.weight" in sd  # the optional head (SPEC 5.3b)
    return cfg


def parse_config_arg(text: Optional[str]) -> dict:
    if not text:
        return {}
    p = Path(text)
    if not text.lstrip().startswith("{") and p.is_file():
        text = p.read_text()
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConversionError(f"--config is neither a JSON object nor a JSON file: {err}")
    if not isinstance(d, dict):
        raise ConversionError("--config must be a JSON object")
    return d


def _config_entry(extra) -> dict:
    c = extra.get("config")
    if c is None:
        return {}
    if isinstance(c, str):
        c = json.loads(c)
    if isinstance(c, ref.MfosConfig):
        c = c.to_dict()
    if not isinstance(c, dict):
        raise ConversionError(f"checkpoint 'config' entry has unsupported type {type(c).__name__}")
    return dict(c)


def croco_kwargs_to_config(kw: dict) -> dict:
    """CroCo kwargs -> MFOS config fields (only those that are present)."""
    out = {}
    if "img_size" in kw:
        s = kw["img_size"]
        if isinstance(s, (list, tuple)):
            if len(set(s)) != 1:
                raise ConversionError(f"non-square CroCo img_size {s} is not supported")
            s = s[0]
        out["img_size"] = int(s)
    for name in ("patch_size", "enc_embed_dim", "enc_depth", "enc_num_heads",
                 "dec_embed_dim", "dec_depth", "dec_num_heads"):
        if name in kw:
            out[name] = int(kw[name])
    if "mlp_ratio" in kw:
        out["mlp_ratio"] = kw["mlp_ratio"]
    if "pos_embed" in kw:
        pe = str(kw["pos_embed"])
        m = re.fullmatch(r"RoPE(\d+(?:\.\d*)?)", pe)
        if not m:
            raise ConversionError(f"CroCo pos_embed {pe!r} is not RoPE: MFOS uses RoPE 2D "
                                  "positions, this checkpoint cannot initialise it")
        out["rope_freq"] = float(m.group(1))
    for name in ("norm_eps",):
        if name in kw:
            out[name] = kw[name]
    return out


def resolve_config(layers: List[Tuple[str, dict]]) -> Tuple[ref.MfosConfig, Dict[str, str]]:
    """Merge config sources, later ones win; returns config and field -> source."""
    merged, source = {}, {}
    for name, d in layers:
        for k, v in d.items():
            merged[k], source[k] = v, name
    fields = [f.name for f in ref.MfosConfig.__dataclass_fields__.values()]
    unknown = sorted(set(merged) - set(fields))
    if unknown:
        raise ConversionError(f"unknown config fields: {unknown}")
    missing = [f for f in fields if f not in merged]
    if missing:
        raise ConversionError(
            f"cannot determine config fields {missing} from the checkpoint (not stored and "
            "not inferable from tensor shapes); pass them with --config, e.g. "
            "--config '{\"img_size\": 224, \"enc_num_heads\": 12, \"dec_num_heads\": 12}'")
    try:
        return ref.MfosConfig.from_dict(merged), source
    except (TypeError, ValueError) as err:
        raise ConversionError(str(err))


# Defaults the SPEC fixes and shapes cannot show (used only when not given).
SPEC_CONSTANTS = {"rope_freq": 100.0, "norm_eps": 1e-6, "conf_mode": "exp"}
# CroCoNet's constructor defaults: a release checkpoint's croco_kwargs only
# lists the arguments that were passed, the others took these values.
# (pos_embed defaults to 'cosine' there; a cosine checkpoint carries
# *_pos_embed tensors, which the shape check rejects by name.)
CROCO_DEFAULTS = {"img_size": 224, "patch_size": 16, "enc_embed_dim": 768, "enc_depth": 12,
                  "enc_num_heads": 12, "dec_embed_dim": 512, "dec_depth": 8,
                  "dec_num_heads": 16, "mlp_ratio": 4}
# MFOS-only structure for a CroCo initialisation (SPEC 5.1 base values).
MFOS_BASE_EXTRAS = {"pose_depth": 1, "pose_dec_depth": 4}


# --------------------------------------------------------------------------
# Shape checking and writing
# --------------------------------------------------------------------------

def check_tensors(sd, cfg, allow_absent=()) -> List[str]:
    """Compare against the expected state_dict; returns the absent keys allowed."""
    expected = ref.expected_shapes(cfg)
    missing = [k for k in expected if k not in sd]
    unexpected = sorted(k for k in sd if k not in expected)
    misshaped = [f"{k}: got {tuple(sd[k].shape)}, expected {expected[k]}"
                 for k in expected if k in sd and tuple(sd[k].shape) != expected[k]]
    absent_ok = [k for k in missing if k.startswith(tuple(allow_absent))]
    missing = [k for k in missing if k not in absent_ok]
    problems = []
    if missing:
        problems.append(f"missing tensors: {missing}")
    if unexpected:
        problems.append(f"unexpected tensors: {unexpected}")
    if misshaped:
        problems.append(f"mis-shaped tensors: {misshaped}")
    if problems:
        raise ConversionError("checkpoint does not match config "
                              f"{cfg.to_json()}:\n  " + "\n  ".join(problems))
    return absent_ok


def _prepare(t: torch.Tensor, f16: bool) -> torch.Tensor:
    t = t.detach().cpu()
    if t.is_floating_point():
        t = t.to(torch.float16 if f16 else torch.float32)
    return t.contiguous()


def convert(input_path, output_path, f16: bool = False, config: Optional[dict] = None,
            log=print) -> dict:
    """Convert one checkpoint; returns a report dict (also printed via `log`)."""
    ckpt = load_checkpoint(input_path)
    layout, sd, extra = detect_layout(ckpt)
    config = config or {}

    if layout == "mfos":
        cfg, source = resolve_config([
            ("spec default", SPEC_CONSTANTS),
            ("shapes", infer_from_shapes(sd)),
            ("checkpoint config", _config_entry(extra)),
            ("--config", config),
        ])
        check_tensors(sd, cfg)
        kept, dropped, absent, contents = dict(sd), [], [], "full"
    else:
        dropped = sorted(k for k in sd if CROCO_DROPPED.match(k))
        kept = {k: v for k, v in sd.items() if not CROCO_DROPPED.match(k)}
        kw = extra.get("croco_kwargs") or {}
        cfg, source = resolve_config([
            ("spec default", {**SPEC_CONSTANTS, **MFOS_BASE_EXTRAS}),
            ("croco default", CROCO_DEFAULTS),
            ("shapes", infer_from_shapes(kept)),
            ("croco_kwargs", croco_kwargs_to_config(kw)),
            ("--config", config),
        ])
        absent = check_tensors(kept, cfg, allow_absent=MFOS_ONLY_PREFIXES)
        contents = "croco_init"

    tensors = {k: _prepare(v, f16) for k, v in kept.items()}
    meta = {"format": "pt", "mfos_config": cfg.to_json(),
            "mfos_format_version": FORMAT_VERSION, "mfos_contents": contents}
    if absent:
        meta["mfos_absent"] = json.dumps(absent)
    nbytes = st_io.save_file(output_path, tensors, meta)

    report = {
        "layout": layout, "contents": contents, "output": str(output_path),
        "dtype": "float16" if f16 else "float32", "tensors": len(tensors),
        "parameters": int(sum(t.numel() for t in tensors.values())), "bytes": nbytes,
        "config": cfg.to_dict(), "config_source": source,
        "dropped": dropped, "absent": absent,
    }
    log(f"{input_path}: detected {'CroCo v2 checkpoint' if layout == 'croco' else 'MFOS reference checkpoint'}")
    log(f"config: {cfg.to_json()}")
    for kind in ("spec default", "croco default"):
        guessed = sorted(k for k, s in source.items() if s == kind)
        if guessed:
            log(f"  not in the checkpoint, {kind}s used for: {guessed}")
    if dropped:
        log(f"dropped {len(dropped)} CroCo-only tensors: {dropped[:4]}{' ...' if len(dropped) > 4 else ''}")
    if absent:
        groups = sorted({k.split('.')[0] for k in absent})
        log(f"absent (MFOS-only, to be trained): {len(absent)} tensors under {groups}")
    log(f"wrote {output_path}: {len(tensors)} tensors, {report['parameters']:,} parameters, "
        f"{report['dtype']}, {nbytes / 1e6:.1f} MB, mfos_contents={contents}")
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input", help="checkpoint (.pth)")
    ap.add_argument("output", help="output .safetensors")
    ap.add_argument("--f16", action="store_true", help="store float tensors as float16")
    ap.add_argument("--config", help="JSON object (or .json file) of MfosConfig fields to set/override")
    args = ap.parse_args(argv)
    try:
        convert(args.input, args.output, f16=args.f16, config=parse_config_arg(args.config))
    except ConversionError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
