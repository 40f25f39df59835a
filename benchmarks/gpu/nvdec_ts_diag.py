"""NVDEC timestamps against OpenCV's, for the defect run G found (frame 1 at 166.67 ms from NVDEC, 33.33 ms from
OpenCV): OpenCV's CAP_PROP_POS_MSEC of the first frames, the container packets' (pts, dts, size) in demux order, and
the keys the decoder hands back with its frames when each packet's pts is set to its sequence number (what
relvis_warp.io.nvdec relies on). Run on the GPU machine: ``python3 benchmarks/gpu/nvdec_ts_diag.py video.mp4``."""

import sys

import cv2
import PyNvVideoCodec as nvc

p = sys.argv[1]
cap = cv2.VideoCapture(p); ocv = []
for i in range(10):
    ok, _ = cap.read(); ocv.append(cap.get(cv2.CAP_PROP_POS_MSEC))
print("opencv ms", [round(x, 2) for x in ocv])
d = nvc.CreateDemuxer(filename=p)
print("tb", d.GetTimebaseNum(), d.GetTimebaseDen(), "fps", d.FrameRate() if hasattr(d, "FrameRate") else None)
pk = []
for i, packet in enumerate(d):
    if i >= 14: break
    pk.append((int(packet.pts), int(packet.dts), int(packet.bsl)))
print("packets (pts, dts, size)", pk)
d = nvc.CreateDemuxer(filename=p)
dec = nvc.CreateDecoder(gpuid=0, codec=d.GetNvCodecId(), usedevicememory=True)
seq = 0; got = []
for i, packet in enumerate(d):
    if i >= 20: break
    orig = int(packet.pts)
    packet.pts = seq; seq += 1
    for f in dec.Decode(packet):
        got.append(int(f.getPTS()) if hasattr(f, "getPTS") else int(f.timestamp))
print("decoder keys (seq assigned per packet)", got[:14])
