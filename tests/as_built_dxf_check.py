"""Reads plansight's as-built.dxf with ezdxf (an independent DXF reader) and
prints, as JSON, what the as-built test checks: the AS-BUILT layer's
polylines (colour, vertex count) and texts, and the entity count per layer."""
import json
import sys

import ezdxf

doc = ezdxf.readfile(sys.argv[1])
msp = doc.modelspace()
layers = {}
for e in msp:
    layers[e.dxf.layer] = layers.get(e.dxf.layer, 0) + 1
polylines = [
    {"color": e.dxf.color, "vertices": len(e), "closed": bool(e.closed)}
    for e in msp.query('LWPOLYLINE[layer=="AS-BUILT"]')
]
texts = [e.dxf.text for e in msp.query('TEXT[layer=="AS-BUILT"]')]
print(json.dumps({"layers": layers, "polylines": polylines, "texts": texts}))
