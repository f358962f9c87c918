#!/usr/bin/env python3
"""Builds a terrain folder of photos that pacer never trained on, for `pacer eval --terrain DIR
--split all` (issue #10's "photos outside data/terrain" figure).

Every photo comes from a Debian package (bookworm), as data/terrain's do, but is a different
source file: the script refuses a file that data/terrain/MANIFEST.tsv already lists, so the
folder stays disjoint from training. It is kept outside the repository on purpose (the held-out
set must not drift into training); rebuild it with

    python3 -m venv /tmp/ho-venv && /tmp/ho-venv/bin/pip install pillow
    /tmp/ho-venv/bin/python bench/heldout/build_heldout_terrain.py --out /work/heldout-terrain

Downloads `ufoai-textures` and `nexuiz-textures` (about 800 MB) with `apt-get download` into
`--cache`. Images are made as data/terrain's were: RGB, short side resized to 256 px (Lanczos),
centre-cropped to 256 x 256. terrains.yaml is data/terrain's, keeping only the classes present.
"""
import argparse
import csv
import pathlib
import shutil
import subprocess
import sys
import zipfile

from PIL import Image

REPO = pathlib.Path(__file__).resolve().parents[2]
PACKAGES = {
    "ufoai-textures": ("2.5-2", "usr/share/games/ufoai/base/0textures.pk3"),
    "nexuiz-textures": ("2.5.2-12", "usr/share/games/nexuiz/data/textures.pk3"),
}

# (group, class, package, path inside the package's texture archive, note). Chosen by eye from
# contact sheets: a top-down ground look that fits the class; none is a file data/terrain uses.
PICKS = [
    ("campus", "concrete", "ufoai-textures", "textures/tex_buildings/concrete004.png", "grey cast concrete"),
    ("campus", "concrete", "ufoai-textures", "textures/tex_buildings/concrete007.png", "light rough concrete"),
    ("campus", "concrete", "ufoai-textures", "textures/tex_ctp1/concrete_g_9.jpg", "smooth grey concrete"),
    ("campus", "asphalt", "ufoai-textures", "textures/tex_streets/street001.png", "dark asphalt"),
    ("campus", "asphalt", "ufoai-textures", "textures/tex_trak/trak4_concrete1a.png", "worn dark asphalt"),
    ("campus", "red_brick", "ufoai-textures", "textures/tex_ctp1/bricks_r_3.jpg", "red-brown brick"),
    ("campus", "red_brick", "ufoai-textures", "textures/tex_ctp1/bricks_r_5.jpg", "bright red brick"),
    ("campus", "yellow_brick", "ufoai-textures", "textures/tex_ctp1/bricks_t_2.jpg", "tan brick"),
    ("campus", "yellow_brick", "ufoai-textures", "textures/tex_ctp1/bricks_t_6.jpg", "large tan pavers"),
    ("campus", "pebble_pavement", "ufoai-textures", "textures/tex_ctp1/concrete_g_8.jpg", "exposed aggregate"),
    ("campus", "pebble_pavement", "ufoai-textures", "textures/tex_ctp1/concrete_g_10.jpg", "brown exposed aggregate"),
    ("campus", "grass", "ufoai-textures", "textures/tex_nature/grass004.jpg", "dark lawn"),
    ("campus", "grass", "ufoai-textures", "textures/tex_nature/grass_mowed_green_a.jpg", "mowed lawn"),
    ("campus", "grass", "ufoai-textures", "textures/tex_ctp1/grass_g_7.jpg", "bright lawn"),
    ("campus", "mulch", "ufoai-textures", "textures/tex_nature/wood_chips02.jpg", "orange wood chips"),
    ("campus", "mulch", "nexuiz-textures", "textures/terrain_data/leafs01.tga", "leaf litter bed"),
    ("campus", "marble_rock", "ufoai-textures", "textures/tex_ctp1/pebbles_m_1.jpg", "loose river pebbles"),
    ("campus", "marble_rock", "ufoai-textures", "textures/tex_nature/rock005.png", "pale veined rock"),
    ("campus", "bush", "ufoai-textures", "textures/tex_nature/leaves4.png", "dense ivy"),
    ("novel", "snow", "nexuiz-textures", "textures/terrain_data/snow01.tga", "fresh snow"),
    ("novel", "sand_dunes", "ufoai-textures", "textures/tex_nature/desert007.png", "rippled sand"),
    ("novel", "soil", "ufoai-textures", "textures/tex_nature/soil002.jpg", "stony soil"),
    ("novel", "dry_grass_field", "nexuiz-textures", "textures/terrain_data/ground02.tga", "dry meadow"),
    ("novel", "moss", "nexuiz-textures", "textures/terrain_data/mossrock01.tga", "moss"),
    ("novel", "dry_mud_cracked", "ufoai-textures", "textures/tex_nature/desert005.png", "cracked dry mud"),
    ("novel", "dirt", "ufoai-textures", "textures/tex_nature/dirt002.png", "dark dirt"),
    ("novel", "sand_fine", "ufoai-textures", "textures/tex_nature/sand.jpg", "fine pink sand"),
    ("novel", "clay", "ufoai-textures", "textures/tex_nature/desert001.png", "orange clay"),
    ("novel", "cobblestone_grey", "ufoai-textures", "textures/tex_buildings/floor_se01.png", "grey and yellow cobbles"),
    ("novel", "stone_setts", "ufoai-textures", "textures/tex_buildings/floor_se02.png", "stone setts"),
    ("novel", "wood_deck", "ufoai-textures", "textures/tex_ctp1/wood_b_3.jpg", "red-brown boards"),
    ("novel", "terracotta_tiles", "ufoai-textures", "textures/tex_ctp1/concrete_s_1.jpg", "terracotta pavers in circles"),
    ("novel", "sandstone_flagstones", "ufoai-textures", "textures/tex_buildings/paving001.png", "crazy-paving flagstones"),
    ("novel", "rocky_dirt", "nexuiz-textures", "textures/terrain_data/rockyground01.tga", "dirt with stones"),
    ("novel", "lakebed_dry", "ufoai-textures", "textures/tex_nature/sp_ground.jpg", "dry pale ground"),
    ("novel", "snow_crust", "ufoai-textures", "textures/tex_nature/snow003.png", "crusted snow"),
    ("novel", "mud_puddles", "nexuiz-textures", "textures/terrain_data/mudground03.tga", "grey mud with puddles"),
]


def fetch(pkg, cache):
    version, archive = PACKAGES[pkg]
    deb = cache / f"{pkg}_{version}_all.deb"
    if not deb.exists():
        subprocess.run(["apt-get", "download", f"{pkg}={version}"], cwd=cache, check=True)
    root = cache / pkg
    if not root.exists():
        subprocess.run(["dpkg", "-x", str(deb), str(root)], check=True)
    return zipfile.ZipFile(root / archive), root


def square256(src):
    im = Image.open(src).convert("RGB")
    w, h = im.size
    s = 256 / min(w, h)
    im = im.resize((max(256, round(w * s)), max(256, round(h * s))), Image.LANCZOS)
    w, h = im.size
    x, y = (w - 256) // 2, (h - 256) // 2
    return im.crop((x, y, x + 256, y + 256)), f"{w}x{h}"


def filtered_yaml(present):
    """data/terrain's terrains.yaml with only the entry lines of classes present."""
    out = []
    for line in (REPO / "data/terrain/terrains.yaml").read_text().splitlines():
        key = line.strip().split(":", 1)[0]
        if line.startswith("  ") and not line.strip().startswith("#") and ":" in line:
            if key not in present:
                continue
        out.append(line)
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("/tmp/heldout-debs"))
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    used = set()
    with open(REPO / "data/terrain/MANIFEST.tsv") as f:
        for row in csv.DictReader(f, delimiter="\t"):
            used.add((row["source_package"], row["original_path_in_package"].split(" -> ")[-1]))
    if args.out.exists():
        shutil.rmtree(args.out)
    (args.out / "licenses").mkdir(parents=True)
    archives = {}
    rows = []
    for group, cls, pkg, path, note in PICKS:
        if (pkg, path) in used:
            sys.exit(f"{pkg}:{path} is in data/terrain already; pick another file")
        if pkg not in archives:
            archives[pkg] = fetch(pkg, args.cache)
            shutil.copy(archives[pkg][1] / f"usr/share/doc/{pkg}/copyright",
                        args.out / "licenses" / f"{pkg}.copyright")
        zf, _ = archives[pkg]
        with zf.open(path) as src:
            im, size = square256(src)
        name = f"{pkg}__{pathlib.Path(path).stem}.png"
        dest = args.out / group / cls / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        im.save(dest)
        archive = "/" + PACKAGES[pkg][1]
        rows.append([group, cls, f"{group}/{cls}/{name}", pkg, PACKAGES[pkg][0],
                     f"{archive} -> {path}", f"see licenses/{pkg}.copyright",
                     f"{note}; resized source {size}"])
    with open(args.out / "MANIFEST.tsv", "w", newline="") as f:
        w = csv.writer(f, delimiter="\t", lineterminator="\n")
        w.writerow(["group", "class", "file", "source_package", "package_version",
                    "original_path_in_package", "license", "note"])
        w.writerows(rows)
    present = {cls for _, cls, _, _, _ in PICKS}
    (args.out / "terrains.yaml").write_text(filtered_yaml(present))
    print(f"{len(rows)} photos of {len(present)} classes in {args.out}")


if __name__ == "__main__":
    main()
