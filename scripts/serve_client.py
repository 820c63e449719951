#!/usr/bin/env python3
"""Posts one depth map to `clothsort serve` and prints the answer (standard library only).

    python3 scripts/serve_client.py tests/data/cloD01158.png
    python3 scripts/serve_client.py frame.png --mask mask.png --depth-scale 0.1 \
        --url http://127.0.0.1:8470

Exit status: 0 with the JSON answer on stdout, 1 with the server's one-line error on stderr
(its `kind` in brackets), 2 if the server cannot be reached.
"""
import argparse
import json
import os
import sys
import urllib.error
import urllib.parse
import urllib.request
import uuid


def multipart(parts):
    """A multipart/form-data body of (field, file name, bytes) parts, and its content type."""
    boundary = uuid.uuid4().hex
    body = bytearray()
    for field, name, data in parts:
        body += (f"--{boundary}\r\nContent-Disposition: form-data; name=\"{field}\"; "
                 f"filename=\"{name}\"\r\nContent-Type: application/octet-stream\r\n\r\n").encode()
        body += data + b"\r\n"
    body += f"--{boundary}--\r\n".encode()
    return bytes(body), f"multipart/form-data; boundary={boundary}"


def classify(url, depth, mask=None, depth_scale=None, timeout=60):
    """The server's JSON answer for the depth file `depth` (and its mask); raises
    urllib.error.HTTPError for an error answer."""
    parts = [("depth", os.path.basename(depth), open(depth, "rb").read())]
    if mask:
        parts.append(("mask", os.path.basename(mask), open(mask, "rb").read()))
    body, content_type = multipart(parts)
    query = "?" + urllib.parse.urlencode({"depth_scale": depth_scale}) if depth_scale else ""
    request = urllib.request.Request(url.rstrip("/") + "/v1/classify" + query, data=body,
                                     headers={"Content-Type": content_type}, method="POST")
    with urllib.request.urlopen(request, timeout=timeout) as answer:
        return json.load(answer)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("depth", help="depth map: 16-bit PNG, TIFF, NPY or PFM")
    p.add_argument("--mask", help="mask PNG (0 background, 1 table, 2 garment)")
    p.add_argument("--depth-scale", type=float, help="mm per stored unit (default 1.0)")
    p.add_argument("--url", default="http://127.0.0.1:8470")
    a = p.parse_args()
    try:
        answer = classify(a.url, a.depth, a.mask, a.depth_scale)
    except urllib.error.HTTPError as e:
        try:
            err = json.load(e)
            print(f"clothsort serve: {e.code}: {err['error']} [{err['kind']}]", file=sys.stderr)
        except ValueError:
            print(f"clothsort serve: {e.code} {e.reason}", file=sys.stderr)
        return 1
    except urllib.error.URLError as e:
        print(f"cannot reach {a.url}: {e.reason}", file=sys.stderr)
        return 2
    print(json.dumps(answer))
    return 0


if __name__ == "__main__":
    sys.exit(main())
