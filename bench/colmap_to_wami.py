#!/usr/bin/env python3
"""COLMAP text model -> wami.cameras JSON, so `wami evaluate` scores COLMAP's cameras exactly as it scores
`wami calibrate`'s (bench/colmap_compare.sh).

    colmap_to_wami.py MODEL_TXT_DIR DATASET_JSON OUT_JSON

Images are matched to the dataset's frames by name (COLMAP's names are relative to the image folder
given to it, the dataset folder here, so they equal the dataset's `image` fields). COLMAP's world frame
is its own (a free network): the file states it, `wami evaluate` aligns it by a similarity. COLMAP's
pixel centres are at +0.5 of ours (docs/conventions.md), so the principal point moves by -0.5.
Python's standard library only (no numpy on a bare Debian)."""
import json
import os
import sys


def read_cameras(path):
    cams = {}
    with open(path) as f:
        for line in f:
            if line.startswith('#') or not line.strip():
                continue
            v = line.split()
            cam_id, model, w, h = int(v[0]), v[1], int(v[2]), int(v[3])
            p = [float(x) for x in v[4:]]
            # -> fx fy cx cy k1 k2 p1 p2 k3 (OPENCV+k3)
            if model == 'SIMPLE_PINHOLE':
                q = [p[0], p[0], p[1], p[2], 0, 0, 0, 0, 0]
            elif model == 'PINHOLE':
                q = [p[0], p[1], p[2], p[3], 0, 0, 0, 0, 0]
            elif model == 'SIMPLE_RADIAL':
                q = [p[0], p[0], p[1], p[2], p[3], 0, 0, 0, 0]
            elif model == 'RADIAL':
                q = [p[0], p[0], p[1], p[2], p[3], p[4], 0, 0, 0]
            elif model == 'OPENCV':
                q = [p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], 0]
            elif model == 'FULL_OPENCV':
                q = [p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]]
            else:
                sys.exit(f'{path}: camera model {model} is not supported (use RADIAL or OPENCV)')
            q[2] -= 0.5
            q[3] -= 0.5
            cams[cam_id] = {'model': 'OPENCV+k3', 'width': w, 'height': h, 'params': q,
                            'params_names': ['fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'p1', 'p2', 'k3'], 'pixel_pitch_m': 0.0}
    return cams


def read_images(path):
    images = []
    with open(path) as f:
        lines = [l for l in f if not l.startswith('#')]
    for i in range(0, len(lines) - 1, 2):  # an image line, then its points line
        v = lines[i].split()
        if len(v) < 10:
            continue
        images.append({'name': v[9], 'camera': int(v[8]), 'q': [float(x) for x in v[1:5]], 't': [float(x) for x in v[5:8]]})
    return images


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__.split('\n\n')[1])
    model, dataset_path, out = sys.argv[1:]
    if os.path.isdir(dataset_path):
        dataset_path = os.path.join(dataset_path, 'dataset.json')
    ds = json.load(open(dataset_path))
    by_name = {f['image']: f['id'] for f in ds['frames']}
    cams = read_cameras(os.path.join(model, 'cameras.txt'))
    images = read_images(os.path.join(model, 'images.txt'))
    if not cams or not images:
        sys.exit(f'{model}: no cameras or no registered images')
    if len(cams) > 1:
        print(f'colmap_to_wami: {len(cams)} cameras; the first is written for all', file=sys.stderr)
    frames = []
    for im in images:
        if im['name'] not in by_name:
            sys.exit(f'{model}/images.txt: image {im["name"]} is not a frame of {dataset_path}')
        frames.append({'frame': by_name[im['name']], 'image': im['name'], 'keyframe': False, 'source': 'colmap',
                       'cam_from_world': {'rotation_wxyz': im['q'], 'translation': im['t']}})
    frames.sort(key=lambda f: f['frame'])
    doc = {'schema': 'wami.cameras', 'version': 1, 'crs': ds.get('crs', ''), 'origin': [0.0, 0.0, 0.0],
           'frame_note': 'COLMAP\'s own world frame (a free network, arbitrary similarity); converted by bench/colmap_to_wami.py',
           'intrinsics': cams[min(cams)], 'frames': frames}
    tmp = out + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(doc, f, indent=1)
    os.replace(tmp, out)
    print(f'colmap_to_wami: {len(frames)} of {len(ds["frames"])} frames registered -> {out}')


if __name__ == '__main__':
    main()
