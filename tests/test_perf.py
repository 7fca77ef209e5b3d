from cdmjax import perf


def test_cpu_model_names_the_cpu_and_its_vector_extension():
    """The throughput records say which CPU they were measured on (rates differ by CPU)."""
    cpu = perf.cpu_model()
    assert isinstance(cpu, str) and cpu
    if open("/proc/cpuinfo").read().count("model name"):  # Linux: "<model name> (<widest extension>)"
        assert cpu.endswith(")") and cpu.rsplit("(", 1)[1][:-1] in ("avx512f", "avx2", "avx", "sse4_2", "none")
