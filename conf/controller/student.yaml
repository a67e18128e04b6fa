# The student CNN: frame → commands (controller=student ckpt=PATH)
name: student
label: student
checkpoint: ${oc.select:ckpt,null}
device: cpu
precision: auto      # fp32 | bf16 | auto (bf16 on CPUs with native bf16: AMX / AVX512-BF16)
quantize: error_feedback   # how the continuous output becomes an integer PCMD: error_feedback
                           #   (the rounding error carried to the next command) | round
