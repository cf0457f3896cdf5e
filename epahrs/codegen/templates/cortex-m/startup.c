/* Minimal Cortex-M start-up: vector table and reset handler for newlib's crt0. */
extern void _start(void);
extern unsigned long __stack;

void Reset_Handler(void);
void Default_Handler(void);

void Reset_Handler(void) {
#if defined(__ARM_FP)
    /* Enable the FPU: full access to coprocessors CP10 and CP11 (CPACR). */
    *(volatile unsigned long *)0xE000ED88UL |= 0xFUL << 20;
    __asm volatile("dsb\n\tisb");
#endif
    _start();
    for (;;) {
    }
}

void Default_Handler(void) {
    for (;;) {
    }
}

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&__stack), Reset_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, 0, 0, 0, 0,
    Default_Handler, Default_Handler, 0, Default_Handler, Default_Handler,
};
