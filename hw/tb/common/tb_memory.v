// The paper's DDR as a behavioural memory (test bench only): the stored bases {cell, z, y, x}
// and their start tables (first_at), loaded from base.hex / first.hex that the C++ model wrote.
// Every lane reads in the same cycle (no bandwidth model; see the README's limits).
`default_nettype none
module tb_memory #(
  parameter integer ROWS = 20, LANES = 10, BASES = 5, AB = 16
) (
  input  wire [ROWS*LANES*AB-1:0]      mem_addr,
  output wire [ROWS*LANES*(AB+96)-1:0] mem_data,
  input  wire [AB-1:0]                 st_pos,
  output wire [BASES*AB-1:0]           st_data
);
  localparam integer R = LANES / BASES;
  localparam integer SPAN = 1 << AB;
  reg [111:0] base_mem [0:BASES*SPAN-1];   // {cell 16, z, y, x} as the model writes it
  reg [15:0] first_mem [0:BASES*SPAN-1];
  integer i;
  initial begin
    for (i = 0; i < BASES * SPAN; i = i + 1) begin  // unwritten words read as 0, never X
      base_mem[i] = 112'd0;
      first_mem[i] = 16'd0;
    end
    $readmemh("base.hex", base_mem);
    $readmemh("first.hex", first_mem);
  end
  genvar g, b;
  generate
    for (g = 0; g < ROWS * LANES; g = g + 1) begin : g_mem
      wire [111:0] w = base_mem[((g % LANES) / R) * SPAN + mem_addr[g * AB +: AB]];
      assign mem_data[g * (AB + 96) +: AB + 96] = {w[96 +: AB], w[95:0]};
    end
    for (b = 0; b < BASES; b = b + 1) begin : g_st
      assign st_data[b * AB +: AB] = first_mem[b * SPAN + st_pos][AB-1:0];
    end
  endgenerate
endmodule
`default_nettype wire
