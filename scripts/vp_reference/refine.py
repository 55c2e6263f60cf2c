"""Refine hand-picked orthogonals and fit their least-squares intersection.

usage: refine.py IMAGE LINES.json [OUT.png]
LINES.json: {"lines": [[ax, ay, bx, by, "label"], ...], "r": 6}
Coordinates are continuous (pixel (i, j) covers [i, i+1) x [j, j+1)).
"""
import sys, json, math
import numpy as np
from PIL import Image, ImageDraw, ImageFilter

def load_gray(path):
    im = Image.open(path).convert('RGB')
    a = np.asarray(im, dtype=np.float64) / 255.0
    # Rec.709 luma on sRGB values (good enough for edge location).
    g = 0.2126 * a[..., 0] + 0.7152 * a[..., 1] + 0.0722 * a[..., 2]
    return im, g

def blur(g, s=1.0):
    r = int(3 * s + 0.5)
    k = np.exp(-np.arange(-r, r + 1) ** 2 / (2 * s * s)); k /= k.sum()
    g = np.apply_along_axis(lambda v: np.convolve(np.pad(v, r, mode='edge'), k, 'valid'), 1, g)
    g = np.apply_along_axis(lambda v: np.convolve(np.pad(v, r, mode='edge'), k, 'valid'), 0, g)
    return g

def bilinear(g, x, y):
    # continuous coords: pixel centre at i + 0.5
    x = x - 0.5; y = y - 0.5
    h, w = g.shape
    x = np.clip(x, 0, w - 1.001); y = np.clip(y, 0, h - 1.001)
    x0 = np.floor(x).astype(int); y0 = np.floor(y).astype(int)
    fx = x - x0; fy = y - y0
    return (g[y0, x0] * (1 - fx) * (1 - fy) + g[y0, x0 + 1] * fx * (1 - fy)
            + g[y0 + 1, x0] * (1 - fx) * fy + g[y0 + 1, x0 + 1] * fx * fy)

def refine(g, a, b, r=6.0, mode='edge'):
    a = np.array(a, float); b = np.array(b, float)
    L = np.linalg.norm(b - a); u = (b - a) / L; n = np.array([-u[1], u[0]])
    ts = np.arange(0.04 * L, 0.96 * L, 1.5)
    offs = np.arange(-r, r + 1e-9, 0.25)
    P = a[None, None, :] + ts[:, None, None] * u + offs[None, :, None] * n
    prof = bilinear(g, P[..., 0], P[..., 1])  # [t, off]
    if mode == 'edge':
        d = np.gradient(prof, 0.25, axis=1)
        sign = np.sign(np.median(d[:, np.argmax(np.abs(d.mean(0)))]))
        d = d * sign
    elif mode == 'absedge':
        d = np.abs(np.gradient(prof, 0.25, axis=1))
    else:  # 'dark' or 'bright' thin line: second derivative extremum
        d = -np.gradient(np.gradient(prof, 0.25, axis=1), 0.25, axis=1)
        if mode == 'dark':
            d = -d
    pts, wts = [], []
    for i, t in enumerate(ts):
        k = int(np.argmax(d[i]))
        if k == 0 or k == len(offs) - 1 or d[i, k] <= 0:
            continue
        y0, y1, y2 = d[i, k - 1], d[i, k], d[i, k + 1]
        den = y0 - 2 * y1 + y2
        dk = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        o = offs[k] + 0.25 * max(-1, min(1, dk))
        pts.append(a + t * u + o * n); wts.append(d[i, k])
    pts = np.array(pts)
    keep = np.ones(len(pts), bool)
    for _ in range(6):
        c = pts[keep].mean(0)
        U, S, Vt = np.linalg.svd(pts[keep] - c)
        dirv = Vt[0]; nor = np.array([-dirv[1], dirv[0]])
        res = (pts - c) @ nor
        mad = np.median(np.abs(res[keep])) + 1e-6
        new = np.abs(res) < max(3.0 * 1.4826 * mad, 0.5)
        if (new == keep).all():
            break
        keep = new
    res_k = res[keep]
    along = (pts[keep] - c) @ dirv
    p0 = c + along.min() * dirv; p1 = c + along.max() * dirv
    return dict(a=p0.tolist(), b=p1.tolist(), c=c.tolist(), n=nor.tolist(),
                rms=float(np.sqrt(np.mean(res_k ** 2))), used=int(keep.sum()), total=len(pts),
                ang_se=float(np.sqrt(np.mean(res_k ** 2)) * math.sqrt(12 / max(keep.sum(), 3)) / (along.max() - along.min())))

def lsq_vp(lines):
    A = np.array([l['n'] for l in lines]); c = np.array([np.dot(l['n'], l['c']) for l in lines])
    V, *_ = np.linalg.lstsq(A, c, rcond=None)
    d = A @ V - c
    n = len(lines)
    s2 = (d @ d) / max(n - 2, 1)
    cov = s2 * np.linalg.inv(A.T @ A)
    return V, d, cov

def main():
    img, spec = sys.argv[1], json.load(open(sys.argv[2]))
    im, g = load_gray(img)
    g = blur(g, spec.get('blur', 1.0))
    out = []
    for l in spec['lines']:
        mode = l[5] if len(l) > 5 else 'edge'
        rr = refine(g, l[0:2], l[2:4], spec.get('r', 6.0), mode)
        rr['label'] = l[4]; rr['picked'] = l[:4]; out.append(rr)
    V, d, cov = lsq_vp(out)
    h, w = g.shape; diag = math.hypot(w, h)
    print(f"image {w}x{h}, diagonal {diag:.1f}")
    for rr, di in zip(out, d):
        ang = math.degrees(math.atan2(rr['b'][1]-rr['a'][1], rr['b'][0]-rr['a'][0]))
        print(f"  {rr['label']:<28} a=({rr['a'][0]:.1f},{rr['a'][1]:.1f}) b=({rr['b'][0]:.1f},{rr['b'][1]:.1f}) "
              f"ang {ang:7.2f} fit rms {rr['rms']:.2f}px used {rr['used']}/{rr['total']}  dist to V {di:+.2f}px")
    # leave-one-out
    loo = []
    for i in range(len(out)):
        Vi, _, _ = lsq_vp(out[:i] + out[i + 1:]) if len(out) > 2 else (V, 0, 0)
        loo.append(np.linalg.norm(Vi - V))
    rms = float(np.sqrt(np.mean(d ** 2)))
    se = float(np.sqrt(np.trace(cov)))
    print(f"V = ({V[0]:.1f}, {V[1]:.1f})  rms line distance {rms:.2f}px  std err (x {math.sqrt(cov[0,0]):.2f}, y {math.sqrt(cov[1,1]):.2f}) |{se:.2f}| px  max LOO shift {max(loo):.2f}px")
    json.dump(dict(V=V.tolist(), rms=rms, se=se, loo=max(loo), lines=out, w=w, h=h), open(sys.argv[2].replace('.json', '.fit.json'), 'w'), indent=1)
    if len(sys.argv) > 3:
        s = min(1.0, 1400 / max(w, h))
        v = im.resize((round(w * s), round(h * s)), Image.LANCZOS)
        dr = ImageDraw.Draw(v)
        for rr in out:
            dr.line([tuple(np.array(rr['a']) * s), tuple(V * s)], fill=(255, 255, 0), width=1)
            dr.line([tuple(np.array(rr['a']) * s), tuple(np.array(rr['b']) * s)], fill=(255, 0, 0), width=2)
        dr.ellipse([V[0] * s - 4, V[1] * s - 4, V[0] * s + 4, V[1] * s + 4], outline=(0, 255, 0), width=2)
        v.save(sys.argv[3])

main()
