# expect: the spec is empty
# (nothing but comments)
