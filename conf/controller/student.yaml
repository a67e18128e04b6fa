# The student CNN: frame → commands (controller=student ckpt=PATH)
name: student
label: student
checkpoint: ${oc.select:ckpt,null}
device: cpu
