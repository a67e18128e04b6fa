# The student CNN: frame → commands (controller=student ckpt=PATH)
name: student
label: student
checkpoint: ${oc.select:ckpt,null}
device: cpu
runtime: auto        # torch | onnx (onnxruntime) | openvino | auto (onnx for a .onnx file, else torch);
                     #   a .ckpt under onnx / openvino is exported once to the cache (nser.deploy.runtime)
precision: auto      # fp32 | bf16 | int8 | auto (torch: bf16 on CPUs with native bf16, AMX / AVX512-BF16;
                     #   onnx / openvino: the file's); bf16: torch or openvino; int8: a quantised .onnx
                     #   from `python -m nser.export ckpt=X export.precision=int8`
conv: direct         # direct | winograd (runtime torch, fp32: batch norm folded, the 3×3 convolutions by
                     #   Winograd F(4×4, 3×3); the same outputs to rounding, faster; nser.deploy.winograd)
quantize: error_feedback   # how the continuous output becomes an integer PCMD: error_feedback
                           #   (the rounding error carried to the next command) | round
