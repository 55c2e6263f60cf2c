# Peer timings for the segmentation benches (scikit-image): felzenszwalb on a
# synthetic image, and route_through_array (minimum-cost path) over 12 polygon
# edges with a Sobel cost. Usage: python peer_segmentation.py WIDTH HEIGHT
# (in the peers venv, see scripts/peers-venv.sh). Prints one JSON line.
import sys, time, json, numpy as np
from skimage.segmentation import felzenszwalb
from skimage.graph import route_through_array
from skimage import filters
W,H=int(sys.argv[1]),int(sys.argv[2])
rng=np.random.default_rng(0)
# a synthetic-ish image: smooth regions + noise
y,x=np.mgrid[0:H,0:W]
img=np.zeros((H,W,3),np.float32)
img[...,0]=0.5+0.3*np.sin(x/W*6)
img[...,1]=0.4+0.3*((x-W/2)**2+(y-H/2)**2<(min(W,H)/4)**2)
img[...,2]=0.3+0.2*(y>H*0.6)
img+=rng.normal(0,0.02,img.shape).astype(np.float32)
img=np.clip(img,0,1)
res={}
t=[]
for i in range(3 if W*H<5e6 else 1):
    t0=time.perf_counter(); seg=felzenszwalb(img, scale=100*(W*H/1e6), sigma=0.8, min_size=int(0.001*W*H)); t.append(time.perf_counter()-t0)
res['felzenszwalb_s']=sorted(t)[len(t)//2]; res['fh_regions']=int(seg.max()+1)
# livewire-like peer: cost from sobel on full image + 12 route_through_array calls (full-image MCP each)
gray=img.mean(axis=2)
cx,cy,r=W/2,H/2,min(W,H)/4
pts=[(int(cy+r*np.sin(a)),int(cx+r*np.cos(a))) for a in np.linspace(0,2*np.pi,13)[:-1]]
t0=time.perf_counter()
g=filters.sobel(gray); cost=1.0/(1e-3+g)
for i in range(12):
    a,b=pts[i],pts[(i+1)%12]
    y0,y1=max(0,min(a[0],b[0])-30),min(H,max(a[0],b[0])+30); x0,x1=max(0,min(a[1],b[1])-30),min(W,max(a[1],b[1])+30)
    route_through_array(cost[y0:y1,x0:x1],(a[0]-y0,a[1]-x0),(b[0]-y0,b[1]-x0),fully_connected=True,geometric=True)
res['mcp_12_segments_s']=time.perf_counter()-t0
print(json.dumps({'size':[W,H],**res}))
