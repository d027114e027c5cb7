"""A mesh as a self-contained HTML scene that can be turned with the mouse, without a kernel.

PyVista's views are static images in a saved notebook or on a documentation page; its trame
backend needs a running kernel, and its HTML export needs the ``trame-pyvista`` component. For the
course's executed notebooks (and the documentation gallery built from them) :func:`scene_html`
writes the mesh into the page itself: a ``<canvas>`` and a few lines of plain JavaScript (no
library, no network) that draw the triangles back to front with Lambert shading. Drag to turn,
wheel to zoom, double-click to reset.
"""
from __future__ import annotations

import base64
import itertools
import json

import numpy as np

from ..core.errors import InvalidInputError

_IDS = itertools.count()

_JS = r"""
(function(){
const el=document.getElementById("%(id)s"), cv=el.querySelector("canvas"), ctx=cv.getContext("2d");
function dec(s,T){const b=atob(s),u=new Uint8Array(b.length);for(let i=0;i<b.length;i++)u[i]=b.charCodeAt(i);return new T(u.buffer);}
const P=dec("%(pos)s",Int16Array), F=dec("%(tri)s",Uint32Array), C=dec("%(col)s",Uint8Array);
const nv=P.length/3, nt=F.length/3, X=new Float32Array(nv*3), depth=new Float32Array(nt), order=new Uint32Array(nt);
let yaw=%(yaw)f, pitch=%(pitch)f, zoom=1.0, drag=null;
function draw(){
  const cy=Math.cos(yaw), sy=Math.sin(yaw), cp=Math.cos(pitch), sp=Math.sin(pitch), W=cv.width, H=cv.height;
  const s=zoom*0.45*Math.min(W,H)/32767;
  for(let i=0;i<nv;i++){const x=P[3*i],y=P[3*i+1],z=P[3*i+2];
    const x1=cy*x+sy*z, z1=-sy*x+cy*z, y1=cp*y-sp*z1, z2=sp*y+cp*z1;
    X[3*i]=W/2+s*x1; X[3*i+1]=H/2-s*y1; X[3*i+2]=z2;}
  for(let t=0;t<nt;t++){order[t]=t;depth[t]=X[3*F[3*t]+2]+X[3*F[3*t+1]+2]+X[3*F[3*t+2]+2];}
  order.sort((a,b)=>depth[a]-depth[b]);
  ctx.fillStyle="#ffffff"; ctx.fillRect(0,0,W,H);
  for(let k=0;k<nt;k++){const t=order[k],a=F[3*t],b=F[3*t+1],c=F[3*t+2];
    const ax=X[3*a],ay=X[3*a+1],bx=X[3*b],by=X[3*b+1],cx=X[3*c],cy_=X[3*c+1];
    const area=(bx-ax)*(cy_-ay)-(by-ay)*(cx-ax); if(area>=0)continue;
    const ux=(X[3*b]-X[3*a]),uy=-(X[3*b+1]-X[3*a+1]),uz=X[3*b+2]-X[3*a+2];
    const vx=(X[3*c]-X[3*a]),vy=-(X[3*c+1]-X[3*a+1]),vz=X[3*c+2]-X[3*a+2];
    const nx=uy*vz-uz*vy, ny=uz*vx-ux*vz, nz=ux*vy-uy*vx, nn=Math.hypot(nx,ny,nz)||1;
    const l=0.35+0.65*Math.abs(nz/nn);
    const r=(C[3*a]+C[3*b]+C[3*c])*l/3, g=(C[3*a+1]+C[3*b+1]+C[3*c+1])*l/3, bl=(C[3*a+2]+C[3*b+2]+C[3*c+2])*l/3;
    ctx.fillStyle="rgb("+(r|0)+","+(g|0)+","+(bl|0)+")"; ctx.strokeStyle=ctx.fillStyle;
    ctx.beginPath(); ctx.moveTo(ax,ay); ctx.lineTo(bx,by); ctx.lineTo(cx,cy_); ctx.closePath(); ctx.fill(); ctx.stroke();}
}
cv.addEventListener("mousedown",e=>{drag=[e.clientX,e.clientY,yaw,pitch];});
window.addEventListener("mouseup",()=>{drag=null;});
cv.addEventListener("mousemove",e=>{if(!drag)return;yaw=drag[2]+(e.clientX-drag[0])*0.01;
  pitch=Math.max(-1.5,Math.min(1.5,drag[3]+(e.clientY-drag[1])*0.01));requestAnimationFrame(draw);});
cv.addEventListener("wheel",e=>{e.preventDefault();zoom*=Math.exp(-e.deltaY*0.001);requestAnimationFrame(draw);},{passive:false});
cv.addEventListener("dblclick",()=>{yaw=%(yaw)f;pitch=%(pitch)f;zoom=1;requestAnimationFrame(draw);});
draw();
})();
"""


def _b64(a):
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def scene_html(vertices, triangles, *, colors=None, scalars=None, clim=None, cmap="magma", unit="", title="",
               size=(420, 420), view=(0.5, 0.15), max_triangles=40000):
    """An HTML snippet with a mesh that can be turned in any browser (for notebooks and the docs).

    Parameters
    ----------
    vertices : (N, 3) float, mm, model frame (y up, z towards the viewer).
    triangles : (T, 3) int, counter-clockwise seen from outside.
    colors : (N, 3) float in [0, 1] (or uint8), optional per-vertex colours.
    scalars : (N,) float, optional per-vertex values drawn with ``cmap`` over ``clim``, with a
        colour bar labelled ``unit``.
    clim : (lo, hi), the scalars' colour range (default: their 1st and 99th percentiles).
    title : str, shown above the view.
    size : (width, height) of the canvas, CSS pixels.
    view : (yaw, pitch) in radians of the initial view.
    max_triangles : int, larger meshes are thinned (every k-th triangle) to keep the page small.

    Returns
    -------
    str, HTML (a ``<div>`` with a ``<canvas>`` and an inline script); display it with
    ``IPython.display.HTML``. About 25 bytes per triangle.
    """
    V = np.asarray(vertices, np.float64)
    Fa = np.asarray(triangles)
    if V.ndim != 2 or V.shape[1] != 3 or Fa.ndim != 2 or Fa.shape[1] != 3 or len(Fa) == 0:
        raise InvalidInputError(f"expected vertices (N, 3) and triangles (T, 3), got {V.shape} and {Fa.shape}")
    if Fa.min() < 0 or Fa.max() >= len(V):
        raise InvalidInputError("triangle indices out of range of the vertices")
    if len(Fa) > max_triangles:
        Fa = Fa[:: int(np.ceil(len(Fa) / max_triangles))]
    used, inv = np.unique(Fa.reshape(-1), return_inverse=True)
    Fc = inv.reshape(-1, 3).astype(np.uint32)
    P = V[used]
    centre = 0.5 * (P.min(0) + P.max(0))
    half = float(np.abs(P - centre).max()) or 1.0
    Pq = np.round((P - centre) / half * 32767).astype(np.int16)
    bar = ""
    if scalars is not None:
        import matplotlib
        s = np.asarray(scalars, np.float64).reshape(-1)
        if s.shape[0] != len(V):
            raise InvalidInputError(f"scalars must have one value per vertex ({len(V)}), got {s.shape[0]}")
        lo, hi = clim if clim is not None else np.nanpercentile(s[used], [1, 99])
        cm = matplotlib.colormaps[cmap]
        col = cm(np.clip((s[used] - lo) / max(hi - lo, 1e-12), 0, 1))[:, :3]
        stops = ", ".join(f"rgb({int(255 * r)},{int(255 * g)},{int(255 * b)})"
                          for r, g, b, _ in cm(np.linspace(0, 1, 8)))
        bar = (f'<div style="display:flex;align-items:center;gap:6px;font:12px sans-serif">{lo:.3g}'
               f'<div style="width:160px;height:10px;background:linear-gradient(to right, {stops})"></div>'
               f'{hi:.3g} {unit}</div>')
    elif colors is not None:
        c = np.asarray(colors)
        col = (c.astype(np.float64) / 255.0 if c.dtype == np.uint8 else c.astype(np.float64))[used]
    else:
        col = np.full((len(used), 3), 0.8)
    C8 = np.round(np.clip(col, 0, 1) * 255).astype(np.uint8)
    ident = f"fxlab-scene-{next(_IDS)}-{abs(hash((Pq.tobytes()[:64], len(Fc)))) % 10 ** 8}"
    js = _JS % {"id": ident, "pos": _b64(Pq), "tri": _b64(Fc), "col": _b64(C8), "yaw": float(view[0]),
                "pitch": float(view[1])}
    w, h = int(size[0]), int(size[1])
    head = f'<div style="font:13px sans-serif">{json.dumps(title)[1:-1]}</div>' if title else ""
    return (f'<div id="{ident}" class="fxlab-scene">{head}<canvas width="{w}" height="{h}" '
            f'style="border:1px solid #ddd;cursor:grab"></canvas>{bar}'
            f'<div style="font:11px sans-serif;color:#666">drag to turn, wheel to zoom, double-click to reset</div>'
            f'<script>{js}</script></div>')
