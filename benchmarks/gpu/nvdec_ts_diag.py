"""NVDEC timestamps against OpenCV's, for the defect run G found (frame 1 at 166.67 ms from NVDEC, 33.33 ms from
OpenCV): OpenCV's CAP_PROP_POS_MSEC of the first frames, the container packets' (pts, dts, size) in demux order, and
the keys the decoder hands back with its frames when each packet's pts is set to its sequence number (what
relvis_warp.io.nvdec relies on). Run on the GPU machine: ``python3 benchmarks/gpu/nvdec_ts_diag.py video.mp4``."""

import itertools
import sys

import cv2
import PyNvVideoCodec as nvc


def main(path: str, n: int = 14) -> None:
    cap = cv2.VideoCapture(path)
    times = []
    for _ in range(n):
        cap.read()
        times.append(round(cap.get(cv2.CAP_PROP_POS_MSEC), 2))
    print("opencv ms", times)
    demux = nvc.CreateDemuxer(filename=path)
    print("time base", demux.GetTimebaseNum(), demux.GetTimebaseDen())
    print("packets (pts, dts, size)", [(int(p.pts), int(p.dts), int(p.bsl)) for p in itertools.islice(demux, n)])
    demux = nvc.CreateDemuxer(filename=path)
    dec = nvc.CreateDecoder(gpuid=0, codec=demux.GetNvCodecId(), usedevicememory=True)
    keys = []
    for seq, packet in enumerate(itertools.islice(demux, n + 8)):
        packet.pts = seq
        keys += [int(f.getPTS()) if hasattr(f, "getPTS") else int(f.timestamp) for f in dec.Decode(packet)]
    print("decoder keys (each packet's pts set to its sequence number)", keys[:n])


if __name__ == "__main__":
    main(sys.argv[1])
